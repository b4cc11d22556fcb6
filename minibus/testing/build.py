"""How a test builds a service and reads how the clock drives it: the one place to adapt
when the service-author API changes.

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
from typing import Any

from minibus.config.spec import RobotSpec
from minibus.service import Service, ServiceContext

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


def build_service(cls: type[Service], spec: RobotSpec | str | Path | dict[str, Any] | None = None,
                  name: str | None = None, params: dict[str, Any] | None = None, *, seed: int = 0,
                  sim: bool = True, run: dict[str, Any] | None = None) -> Service:
    """A ``cls`` service configured from ``spec`` as the runner would configure it.

    ``name`` and ``params`` default to the spec's entry for it (:func:`spec_entry`), else
    the class's name in lower case and no params; ``run``: run options beside ``sim``
    (``state_dir``, ``model``); ``seed``: the run's seed.
    """
    robot = load_spec(spec)
    entry = spec_entry(robot, cls, name)
    name = name or (entry.name if entry is not None else cls.__name__.lower())
    if params is None:
        params = dict(entry.params) if entry is not None else {}
    phase = entry.phase if entry is not None else None
    ctx = ServiceContext.of(cls, robot, name, params, robot_id=robot.runtime.robot_id, seed=seed,
                            run={"sim": sim, **(run or {})}, phase=phase, health_period=3600.0)
    return cls(ctx)


def tick_phase(service: Service) -> int | None:
    """The phase whose ticks ``service`` hears, ``None`` when the clock does not drive it:
    its ``phase`` (``None``: none); where the class also says ``stepped`` (the older API,
    with a phase on every service), only a stepped one or one with ``on_tick``."""
    phase = getattr(service, "phase", None)
    if phase is None:
        return None
    if hasattr(type(service), "stepped") and not service.stepped and getattr(service, "on_tick", None) is None:
        return None
    return int(phase)


def is_stepped(service: Service) -> bool:
    """Whether the clock waits for ``service``'s acknowledgement of each tick: its
    ``stepped`` where the class says, else whether it has a phase."""
    if hasattr(type(service), "stepped"):
        return bool(service.stepped)
    return tick_phase(service) is not None


def declared_publications(service: Service) -> tuple[str, ...]:
    """The key expressions ``service`` declares it publishes on (strings or ``Pub``-like)."""
    return tuple(str(getattr(p, "key", p)) for p in service.topics().publishes)
