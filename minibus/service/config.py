"""What a service is configured with: its ``Config`` and the context a runner builds.

:class:`ServiceConfig` is the base of a service's ``Config`` (its ``params:``, frozen,
unknown keys refused; :meth:`ServiceConfig.from_spec` takes what the service needs of the
robot spec into :func:`derived` fields and raises ``ValueError`` for what the spec cannot
serve). :class:`ServiceContext` is what a runner hands a service: name, robot, its config,
vocabulary, trust bounds, seed and :class:`RunOptions`. Invalid params are a one-line
:class:`~minibus.errors.ConfigError` naming the service.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from minibus.bus import BusSettings
from minibus.bus.schemas import Vocabulary
from minibus.bus.trust import TrustSettings
from minibus.errors import format_validation_error

if TYPE_CHECKING:
    from minibus.service.base import Service


def derived(default: Any = None, description: str = "", *, factory: Callable[[], Any] | None = None) -> Any:
    """A :class:`ServiceConfig` field taken from the robot spec by ``from_spec``, never
    from ``params:`` (naming it there is an unknown key); ``factory`` makes its default."""
    if factory is not None:
        return Field(default_factory=factory, description=description, json_schema_extra={"derived": True})
    return Field(default, description=description, json_schema_extra={"derived": True})


C = TypeVar("C", bound="ServiceConfig")


class ServiceConfig(BaseModel):
    """Base of a service's ``Config``: its ``params:`` (unknown keys refused), frozen.

    Override :meth:`from_spec` to take what the service needs of the robot spec into
    :func:`derived` fields, or to refuse what the spec cannot serve (``ValueError``)."""

    model_config = ConfigDict(extra="forbid", frozen=True, arbitrary_types_allowed=True)

    @classmethod
    def from_spec(cls: type[C], spec: Any, params: dict[str, Any]) -> C:
        """The config of a service with ``params`` on the validated robot ``spec``
        (:class:`~minibus.config.spec.RobotSpec`; ``None`` for a tool run without one).

        When is this called? Once, when the robot config is loaded (every problem is
        found before any process starts) and again where the service is built.
        What to do here? Validate ``params`` (``super().from_spec``), take what the
        service needs of ``spec`` with ``model_copy(update=...)`` into derived fields,
        and raise ``ValueError(message)``, or ``ValueError(param, message)`` for a
        problem with one param, for what the spec must refuse. Do no I/O but reading
        the files the params name."""
        return cls.model_validate(params)

    @classmethod
    def reads(cls, spec: Any, params: dict[str, Any]) -> list[str]:
        """The device kinds whose readings this service brings onto the bus (a sensor
        adapter's, a replay's): the robot spec checks each perceived device is read."""
        return []

    @classmethod
    def derived_fields(cls) -> set[str]:
        return {
            name
            for name, f in cls.model_fields.items()
            if isinstance(f.json_schema_extra, dict) and f.json_schema_extra.get("derived")
        }


@dataclass(frozen=True)
class RunOptions:
    """What the runner tells a service of the run: a simulation or not, where the robot's
    state lives (``temporary_state``: deleted when the run ends) and the model to start
    from (``minibus up --state``, ``--model``); ``degraded``: a device service that cannot
    open its device runs on without it (``minibus up --degraded``)."""

    sim: bool = False
    state_dir: str | None = None
    temporary_state: bool = False
    model: str | None = None
    degraded: bool = False

    @classmethod
    def of(cls, options: dict[str, Any] | None) -> RunOptions:
        known = {k: v for k, v in (options or {}).items() if k in cls.__dataclass_fields__}
        return cls(**known)


@dataclass
class ServiceContext:
    """What a runner gives a service: its name and robot, its ``settings`` (an instance of
    the class's ``Config``: :meth:`Service.configure`; ``None``: its defaults), the bus, the
    vocabulary, the robot's trust bounds, and how it is run (phase and stepping as
    deployed, seed, run options). Never the robot spec or the raw config."""

    name: str
    robot_id: str = "mini"
    settings: ServiceConfig | None = None  # the service's config, built from its params and the spec
    bus: BusSettings = field(default_factory=BusSettings)
    vocabulary: Vocabulary = field(default_factory=Vocabulary)
    trust: TrustSettings = field(default_factory=TrustSettings)  # the robot's ``trust:`` bounds
    restarts: int = 0
    health_period: float = 1.0
    phase: int | None = None  # the phase this service works in as deployed (default: its class's)
    stepped: bool | None = None  # whether the clock waits for it as deployed (default: its phase says)
    seed: int = 0  # the run's seed; a service derives its own generator with rng()
    run: RunOptions = field(default_factory=RunOptions)

    @classmethod
    def of(
        cls, service: type[Service], spec: Any, name: str, params: dict[str, Any] | None = None, **kw: Any
    ) -> ServiceContext:
        """A context for ``service`` on the validated robot ``spec``: its config, the spec's
        vocabulary and trust bounds (``kw`` may set the others)."""
        if spec is not None:
            kw.setdefault("vocabulary", spec.vocabulary)
            kw.setdefault("trust", spec.runtime.trust)
        return cls(name=name, settings=service.configure(spec, name, params or {}), **kw)


def _first_error(exc: ValidationError) -> str:
    return format_validation_error(exc, first=True)
