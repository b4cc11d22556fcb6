"""How a test builds a service as a runner would, and reads how the clock drives it.

Inputs: a service class, a robot spec (a :class:`~minibus.config.spec.RobotSpec`, a
config path or mapping, or ``None`` for an empty config) and optionally its name and
params (by default those of the spec's first entry of that class).
Outputs: :func:`build_service` gives the configured, unstarted service (no I/O);
:func:`tick_phase` the phase whose ticks it hears (``None``: none); :func:`is_stepped`
whether it acknowledges each tick; :func:`declared_publications` the key expressions it
declares it publishes on.
Failures: a ``ConfigError`` from the spec or the service's own configuration.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any, TypeVar

from minibus.config.spec import RobotSpec
from minibus.service import Phase, Service
from minibus.testing.harness import service

S = TypeVar("S", bound=Service)

__all__ = ["build_service", "declared_publications", "is_stepped", "load_spec", "spec_entry", "tick_phase"]


def load_spec(spec: RobotSpec | str | Path | dict[str, Any] | None) -> RobotSpec:
    """``spec`` as a validated :class:`RobotSpec` (a path is loaded, a mapping validated)."""
    if isinstance(spec, RobotSpec):
        return spec
    if spec is None:
        return RobotSpec.from_mapping({}, "empty config")
    if isinstance(spec, (str, Path)):
        return RobotSpec.load(spec)
    return RobotSpec.from_mapping(spec)


def spec_entry(spec: RobotSpec, cls: type[Service], name: str | None = None) -> Any:
    """The spec's service entry named ``name``, else its first entry of class ``cls``, or ``None``."""
    for entry in spec.runtime.services:
        if name is not None:
            if entry.name == name:
                return entry
            continue
        module, _, attr = entry.cls.partition(":")
        try:
            if getattr(importlib.import_module(module), attr, None) is cls:
                return entry
        except ImportError:
            continue
    return None


def build_service(
    cls: type[S],
    spec: RobotSpec | str | Path | dict[str, Any] | None = None,
    name: str | None = None,
    params: dict[str, Any] | None = None,
    *,
    seed: int = 0,
    sim: bool = True,
    run: dict[str, Any] | None = None,
) -> S:
    """A ``cls`` service configured from ``spec`` as the runner would configure it.

    ``name`` and ``params`` default to the spec's entry for it (:func:`spec_entry`), else
    the class's name in lower case and no params; the entry's ``phase:`` and ``stepped:``
    overrides are its deployment's; ``run``: run options beside ``sim`` (``state_dir``,
    ``model``); ``seed``: the run's seed. Built by :func:`minibus.testing.harness.service`
    (no bus, no I/O).
    """
    robot = load_spec(spec)
    entry = spec_entry(robot, cls, name)
    name = name or (entry.name if entry is not None else cls.__name__.lower())
    if params is None:
        params = dict(entry.params) if entry is not None else {}
    return service(
        cls,
        name,
        params,
        config=robot,
        robot_id=robot.runtime.robot_id,
        seed=seed,
        run={"sim": sim, **(run or {})},
        health_period=3600.0,
        phase=entry.phase if entry is not None else None,
        stepped=entry.stepped if entry is not None else None,
    )


def tick_phase(service: Any) -> int | None:
    """The phase whose ticks ``service`` hears: its ``phase`` (the deployment's
    ``phase:`` when it has one), ``None`` when the clock does not drive it."""
    phase = getattr(service, "phase", None)
    return None if phase is None else int(phase)


def is_stepped(service: Any) -> bool:
    """Whether the clock waits for ``service``'s acknowledgement of each tick: the
    deployment's ``stepped:`` (its context's) when it says, else whether it has a phase
    other than :attr:`Phase.EXPRESS` (ticked last, never waited for)."""
    override = getattr(getattr(service, "ctx", None), "stepped", None)
    if override is not None:
        return bool(override)
    phase = tick_phase(service)
    return phase is not None and phase != Phase.EXPRESS


def declared_publications(service: Service) -> tuple[str, ...]:
    """The key expressions ``service`` declares it publishes on (its ``topics()``: each
    ``Pub``'s key, its health and its acknowledgements)."""
    return tuple(service.topics().publishes)
