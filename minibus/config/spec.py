"""The robot spec: the whole ``robot.yaml`` as one typed model, validated once.

:class:`RobotSpec` holds every section of a robot config: the model's (``processes``,
``homeostasis``, ``dopamine``, ``arbiter``, ``users``, validated by
:mod:`minibus.model.config`), the runtime's (``robot_id``, ``bus``, ``supervisor``,
``clock``, ``services``, ``trust``, ``metrics``, :mod:`minibus.config.runtime`) and the device
kinds it adds (``devices``, :mod:`minibus.config.devices`).

Input: the raw mapping (:meth:`RobotSpec.from_mapping`) or a file (:meth:`RobotSpec.load`).
Output: the validated spec, with the action services derived from the processes and each
process's stimulus binding (:class:`SensorBinding`, :class:`Perceived`).
Failure: the first problem found, in a section or a cross-reference between them
(:meth:`RobotSpec.problems`), is a :class:`~minibus.errors.ConfigError` of one line,
``<file>: <dotted.path>: <what is wrong>``; the CLI prints it and exits 2."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from minibus.bus.schemas import Vocabulary
from minibus.config.devices import DeviceKind, DeviceKindSpec, DeviceRegistry
from minibus.config.imports import load_class
from minibus.config.runtime import DEFAULT_DT, RuntimeConfig, ServiceSpec
from minibus.errors import ConfigError
from minibus.model.config import MODEL_SECTIONS, ModelConfig, apply_overrides, format_validation_error, load_yaml

#: the service class an action is run by when the config declares none
ACTION_SERVICE = "services.actions:ActionService"

SPEC_SECTIONS = ("devices",)


class SensorBinding(BaseModel):
    """How the robot perceives one process's stimulus: a process's ``sensor`` binding::

    {device: photosensor, below: 0.2, above: 0.3}   # level: present below `below` (hysteresis `above`)
    {device: rfid, tag: broccoli}                   # tag: present while that tag is on the reader
    {device: camera}                                # presence: present while someone is there
    {device: touch, gesture: caress, hold: 3}       # gesture: present `hold` s after each such touch
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    device: str = Field(min_length=1, description="the device kind that perceives the stimulus")
    tag: str | None = Field(
        None, pattern=r"^[A-Za-z0-9_\-]+$", description="tag readers: the tag (default: the stimulus's name)"
    )
    gesture: Literal["caress", "hit"] | None = Field(None, description="touch: the gesture that is the stimulus")
    below: float = Field(0.2, ge=0, le=1, description="level: present below this level")
    above: float = Field(0.3, ge=0, le=1, description="level: absent again above this level (hysteresis)")
    hold: float = Field(3.0, gt=0, description="gesture: seconds the stimulus stays after a touch")

    @model_validator(mode="after")
    def _levels(self) -> SensorBinding:
        if self.above < self.below:
            raise ValueError("above must be >= below")
        return self


@dataclass(frozen=True)
class Perceived:
    """One stimulus, the device kind that perceives it and how (the process's binding)."""

    stimulus: str
    action: str
    deficit: str
    device: DeviceKind
    binding: SensorBinding

    @property
    def tag(self) -> str:
        return self.binding.tag or self.stimulus


class RobotSpec(BaseModel):
    """The whole robot config (see the module docstring); build it with :meth:`from_mapping`.

    Besides its ``sensor`` binding (:class:`SensorBinding`), a process may say ``ask``
    (what Mini says asking for its stimulus: :attr:`asks`) and ``expression`` (how its
    action is expressed while it runs, an expression definition ``{priority, commands:
    {resource: {command, params}}}``; none: a happy face: :attr:`expressions`).

    Action services are derived from the processes: a process whose action no
    ``services.actions:ActionService`` entry runs gets one (named after the action, in group
    ``actions``). Adding a process is one entry in ``processes`` (plus its device's sensor
    service when it needs a new kind of device).
    """

    model_config = ConfigDict(extra="forbid", arbitrary_types_allowed=True)

    runtime: RuntimeConfig
    model: ModelConfig | None = None  #: None: the config has no processes (a fragment; see require_model)
    bindings: dict[str, SensorBinding] = Field(default_factory=dict)  #: stimulus -> binding
    asks: dict[str, str] = Field(default_factory=dict)  #: stimulus -> what Mini says asking for it
    #: action -> how Mini expresses it while it runs (an expression definition; the
    #: expression manager checks its resources)
    expressions: dict[str, dict[str, Any]] = Field(default_factory=dict)
    devices: dict[str, DeviceKindSpec] = Field(default_factory=dict)
    source: str = "config"

    # -- loading -------------------------------------------------------------------------
    @classmethod
    def from_mapping(cls, raw: dict[str, Any], source: str = "config") -> RobotSpec:
        """Validate the whole config and its cross-references; a ConfigError of one line.

        The cross-references (:meth:`problems`):

        * each process says how its stimulus is perceived (``sensor: {device: <kind>, ...}``),
          the kind is known and, when the config lists services, a service reads it (its
          ``Config.reads``);
        * each service's class loads and its ``Config.from_spec`` accepts its params on this
          spec (a sensor or actuator its kind, an action service its action, files it names);
        * ``clock.dt`` (when given), ``homeostasis.dt`` and ``dopamine.dt`` agree.

        The first problem found is ``<file>: <dotted.path>: <what is wrong>`` (processes
        named by their ``name``).
        """
        if not isinstance(raw, dict):
            raise ConfigError(f"{source}: the top level must be a mapping")
        from minibus.config.runtime import RUNTIME_SECTIONS

        known = set(RUNTIME_SECTIONS) | set(MODEL_SECTIONS) | set(SPEC_SECTIONS)
        unknown = sorted(k for k in raw if k not in known)
        if unknown:
            raise ConfigError(f"{source}: {unknown[0]}: unknown section (sections: {', '.join(sorted(known))})")
        runtime = _validated(RuntimeConfig, {k: raw[k] for k in RUNTIME_SECTIONS if k in raw}, raw, source)
        devices = _validated(_Devices, {"devices": raw.get("devices") or {}}, raw, source).devices
        model = ModelConfig.from_mapping(raw, source) if raw.get("processes") is not None else None
        bindings: dict[str, SensorBinding] = {}
        asks: dict[str, str] = {}
        expressions: dict[str, dict[str, Any]] = {}
        for i, p in enumerate(raw.get("processes") or []):
            name = p.get("name", i)
            if p.get("sensor") is None:
                raise ConfigError(
                    f"{source}: processes.{name}.sensor: stimulus {p.get('stimulus')!r} has no "
                    "sensor binding (which device perceives it, e.g. {device: rfid})"
                )
            b = _validated(SensorBinding, p["sensor"], raw, source, prefix=f"processes.{name}.sensor")
            bindings[p["stimulus"]] = b
            if p.get("ask") is not None:
                asks[p["stimulus"]] = str(p["ask"])
            if p.get("expression") is not None:
                if not isinstance(p["expression"], dict):
                    raise ConfigError(
                        f"{source}: processes.{name}.expression: an expression definition "
                        "({priority, commands: {resource: {command, params}}})"
                    )
                expressions[p["action"]] = p["expression"]
        spec = cls(
            runtime=runtime,
            model=model,
            bindings=bindings,
            asks=asks,
            expressions=expressions,
            devices=devices,
            source=source,
        )
        spec._derive_actions()
        spec._cross_check()
        if runtime.clock.dt is None:  # one dt: the model's, unless the clock says (and agrees)
            runtime.clock.dt = model.homeostasis.dt if model is not None else DEFAULT_DT
        return spec

    @classmethod
    def load(cls, path: str | Path, overrides=()) -> RobotSpec:
        path = Path(path)
        raw = apply_overrides(load_yaml(path), overrides) if overrides else load_yaml(path)
        return cls.from_mapping(raw, str(path))

    def with_runtime(self, runtime: RuntimeConfig) -> RobotSpec:
        """This spec with ``runtime`` in place of its own (a run's changes: endpoint,
        security, ...); the model and the bindings are shared."""
        return self.model_copy(update={"runtime": runtime})

    # -- what services read ----------------------------------------------------------------
    @cached_property
    def registry(self) -> DeviceRegistry:
        return DeviceRegistry.of(self.devices)

    def require_model(self) -> ModelConfig:
        """The model sections; a ConfigError when the config has no processes."""
        if self.model is None:
            raise ConfigError(f"{self.source}: missing section 'processes'")
        return self.model

    @cached_property
    def perceived(self) -> dict[str, Perceived]:
        """stimulus -> how it is perceived, in process order."""
        if self.model is None:
            return {}
        return {
            p.stimulus: Perceived(
                p.stimulus,
                p.action,
                p.deficit,
                self.registry.sensor(self.bindings[p.stimulus].device),
                self.bindings[p.stimulus],
            )
            for p in self.model.processes
        }

    def perceived_by(self, device: str) -> list[Perceived]:
        return [p for p in self.perceived.values() if p.device.name == device]

    @property
    def sensed_devices(self) -> list[str]:
        """The device kinds some stimulus is perceived by, in process order."""
        return list(dict.fromkeys(p.device.name for p in self.perceived.values()))

    @cached_property
    def read_devices(self) -> list[str]:
        """The device kinds an enabled service brings readings of (its Config's ``reads``), in
        service order."""
        out: list[str] = []
        for s in self.runtime.services:
            if s.enabled and _loads(s.cls):
                out.extend(_service_class(s.cls).Config.reads(self, s.params))
        return list(dict.fromkeys(out))

    @property
    def feedback_devices(self) -> list[str]:
        """Gesture devices (touch) whose touches are the user's feedback: those a service
        reads, or every built-in one when the config lists no services."""
        devices = self.read_devices if self.runtime.services else self.registry.sensors()
        return [d for d in devices if d in self.registry.kinds and self.registry.kinds[d].sense == "gesture"]

    @property
    def presence_devices(self) -> list[str]:
        """The devices that see who is in front of the robot (their readings name the user)."""
        return [d for d in self.sensed_devices if self.registry.kinds[d].sense == "presence"]

    @property
    def user_stimulus(self) -> str | None:
        """The stimulus that is the user being there (the first one a presence device perceives)."""
        return next((p.stimulus for p in self.perceived.values() if p.device.sense == "presence"), None)

    @property
    def vocabulary(self) -> Vocabulary:
        m = self.model
        if m is None:
            return Vocabulary()
        return Vocabulary(
            stimuli=frozenset(m.stimulus_names),
            actions=frozenset(m.action_names),
            processes=frozenset(m.process_names) | frozenset(m.deficit_names),
        )

    @property
    def dt(self) -> float:
        """Seconds of robot time per step (``clock.dt``, the model's dt when left out)."""
        return self.runtime.clock.dt

    # -- derivation and checks ---------------------------------------------------------------
    def _derive_actions(self) -> None:
        if self.model is None or not self.runtime.services:
            return
        served = {s.params.get("action") for s in self.runtime.services if s.cls == ACTION_SERVICE}
        names = {s.name for s in self.runtime.services}
        for action in self.model.action_names:
            if action in served:
                continue
            name = action if action not in names else f"action_{action}"
            self.runtime.services.append(
                ServiceSpec.model_validate(
                    {"name": name, "class": ACTION_SERVICE, "group": "actions", "params": {"action": action}}
                )
            )
            names.add(name)

    def _cross_check(self) -> None:
        problems = self.problems()
        if problems:
            where, what = problems[0]
            raise ConfigError(f"{self.source}: {where}: {what}")

    def problems(self) -> list[tuple[str, str]]:
        """Every cross-reference that does not hold, as (dotted path, message): service
        classes, the processes' bindings and dt, each service's config (its own checks of
        its params against the spec: :meth:`~minibus.service.ServiceConfig.from_spec`),
        then whether every perceived device is read."""
        out: list[tuple[str, str]] = []
        reg = self.registry
        m = self.model
        services: list[ServiceSpec] = []
        for s in self.runtime.services:
            if not s.enabled:
                continue
            try:
                _service_class(s.cls)
            except ConfigError as exc:
                out.append((f"services.{s.name}.class", str(exc)))
                continue
            services.append(s)
        bound = True  # every binding names a known sensor kind (the services' configs read them)
        if m is not None:
            for p in m.processes:
                b = self.bindings[p.stimulus]
                where = f"processes.{p.name}.sensor"
                kind = reg.kinds.get(b.device)
                if kind is None or kind.role != "sensor":
                    out.append(
                        (
                            f"{where}.device",
                            f"unknown sensor kind {b.device!r}; known: "
                            f"{', '.join(reg.sensors())} (add one under `devices:`)",
                        )
                    )
                    bound = False
                    continue
                if kind.sense == "gesture" and b.gesture is None:
                    out.append((f"{where}.gesture", f"a {b.device} binding names its gesture (caress or hit)"))
            tags: dict[tuple[str, str], str] = {}
            for p in m.processes:
                b = self.bindings[p.stimulus]
                kind = reg.kinds.get(b.device)
                if kind is not None and kind.sense == "tag":
                    key = (b.device, b.tag or p.stimulus)
                    if key in tags:
                        out.append(
                            (
                                f"processes.{p.name}.sensor.tag",
                                f"tag {key[1]!r} of {b.device} already means {tags[key]!r}",
                            )
                        )
                    tags[key] = p.stimulus
            clock_dt = self.runtime.clock.dt
            if clock_dt is not None and abs(clock_dt - m.homeostasis.dt) > 1e-12:
                out.append(
                    (
                        "clock.dt",
                        f"{clock_dt:g} disagrees with homeostasis.dt and dopamine.dt "
                        f"({m.homeostasis.dt:g}): one step is one dt for every service (leave clock.dt out "
                        "to use the model's)",
                    )
                )
        if bound:
            for s in services:
                problem = _config_problem(s, self)
                if problem is not None:
                    out.append(problem)
                    break  # one service's config at a time: the next may depend on what it fixes
        if m is not None and not out and self.runtime.services:
            for p in m.processes:
                b = self.bindings[p.stimulus]
                if b.device not in self.read_devices:
                    out.append(
                        (
                            f"processes.{p.name}.sensor",
                            f"no sensor service reads a {b.device!r} device, "
                            f"so stimulus {p.stimulus!r} can never be perceived (add a "
                            f"services.sensors:SensorService with params.device: {b.device})",
                        )
                    )
        return out


class _Devices(BaseModel):
    model_config = ConfigDict(extra="forbid")

    devices: dict[str, DeviceKindSpec] = Field(default_factory=dict)

    @field_validator("devices")
    @classmethod
    def _new(cls, devices: dict[str, DeviceKindSpec]) -> dict[str, DeviceKindSpec]:
        from minibus.bus.keys import check_segment
        from minibus.config.devices import BUILTIN_KINDS

        for name in devices:
            check_segment(name, "device kind")
            if name in BUILTIN_KINDS:
                raise ValueError(f"device kind {name!r} is built in")
        return devices


def _service_class(cls_path: str):
    """The service class a config names; a ConfigError if it does not load."""
    from minibus.service import Service

    return load_class(cls_path, Service, "service class")


def _config_problem(s: ServiceSpec, spec: RobotSpec) -> tuple[str, str] | None:
    """What the service's class refuses of its ``params`` on this spec (its Config), and
    the adapter class it names (when it names one): checked at load, where a child
    process would die on them later."""
    from pydantic import ValidationError

    cls = _service_class(s.cls)
    where = f"services.{s.name}.params"
    derived = sorted(cls.Config.derived_fields() & set(s.params))
    if derived:
        return where, f"{derived[0]}: unknown key"
    try:
        config = cls.Config.from_spec(spec, dict(s.params))
    except ValidationError as exc:
        return where, format_validation_error(exc, first=True)
    except (ValueError, KeyError, ConfigError) as exc:
        if isinstance(exc, ValueError) and len(exc.args) == 2:  # (param, message)
            return f"{where}.{exc.args[0]}", str(exc.args[1])
        return where, str(exc.args[0]) if exc.args else str(exc)
    adapter = getattr(config, "adapter", None)
    if isinstance(adapter, str):
        from hardware_adapters.base import Adapter

        try:
            load_class(adapter, Adapter, "adapter")
        except ConfigError as exc:
            return f"{where}.adapter", str(exc)
    return None


def _loads(cls_path: str) -> bool:
    try:
        _service_class(cls_path)
    except ConfigError:
        return False
    return True


def _validated(model: type[BaseModel], data: Any, raw: Any, source: str, prefix: str = ""):
    """``model`` validated from ``data``; a ConfigError naming the place (under ``prefix``)."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        if not prefix:
            raise ConfigError(f"{source}: {format_validation_error(exc, raw)}") from None
        loc = exc.errors(include_url=False)[0]["loc"]
        msg = format_validation_error(exc, first=True)  # "key: message", or the message alone
        what = msg.split(": ", 1)[-1] if loc else msg
        raise ConfigError(f"{source}: {'.'.join([prefix, *map(str, loc)])}: {what}") from None


def check_robot_file(path: str | Path | None) -> RobotSpec | None:
    """Validate a robot config file as a whole when it is one (it lists ``services``):
    what ``minibus train`` and ``minibus experiment`` read is the robot ``up`` would run."""
    from minibus.config.runtime import default_config_path

    path = Path(path) if path is not None else default_config_path()
    if not path.exists():
        return None  # the model loader says so, in its words
    raw = load_yaml(path)
    return RobotSpec.from_mapping(raw, str(path)) if raw.get("services") else None


# -- one spec per config dict (the services of one child process share it) ----------------
_CACHE: dict[int, tuple[dict, RobotSpec]] = {}


def spec_of(raw: dict[str, Any], source: str = "config") -> RobotSpec:
    """The spec of ``raw``, validated once per dict object (services of a group share it)."""
    hit = _CACHE.get(id(raw))
    if hit is not None and hit[0] is raw:
        return hit[1]
    spec = RobotSpec.from_mapping(raw, source)
    if len(_CACHE) > 64:
        _CACHE.clear()
    _CACHE[id(raw)] = (raw, spec)
    return spec


def parse_runtime(raw: dict[str, Any], source: str = "config") -> RuntimeConfig:
    """The runtime part of the whole robot spec (:mod:`minibus.config.spec`), validated with every
    cross-reference; its services include the action services derived from the processes."""
    return spec_of(raw, source).runtime.model_copy(deep=True)  # the caller's to change (--endpoint, ...)


def vocabulary_of(raw: dict[str, Any]) -> Vocabulary:
    """The stimuli, actions and processes named by the config's ``processes`` list."""
    return spec_of(raw).vocabulary
