"""The service base class: one lifecycle, written down once.

::

    narrow(spec, params)   classmethod: this class's own settings from the robot spec
    __init__(ctx)      configure only: validate params, take ctx.settings, no I/O
    await start(bus)   health queryable, subscribe, on_start(), then liveliness token
        ... handlers run one at a time, in arrival order (see minibus.bus), never
            before on_start has returned: what arrives meanwhile waits (bounded, in order) ...
        on_<message>(msg)   a handler a subclass registered in subscriptions()
        on_tick(tick)       every clock tick, if the subclass defines it
    await stop()       on_stop(), then the bus undeclares everything in reverse

A subclass sets ``Params`` (a pydantic model of its ``params:`` config) and, when it
needs anything of the robot spec, ``Settings`` (a frozen dataclass) with the classmethod
:meth:`Service.narrow` that takes it from the validated spec: a service is given those
settings and the vocabulary, never the spec or the raw config. It overrides
``subscriptions()`` to declare what it listens to, ``publications()`` to declare the keys
it publishes on, and ``on_tick`` if it is driven by the clock. :meth:`Service.topics`
gathers both (plus the health, acknowledgement, tick and liveliness keys every service
uses): ``minibus security init`` derives the router's access control from them, so a
service may publish only where it declared it does. A *stepped* service (``stepped = True``) acknowledges each tick once its step is
done, so the lock-step clock can wait for it; by default the acknowledgement is sent
right after ``on_tick`` returns, and a service whose step ends later (on another
message) sets ``ack_after_tick = False`` and calls :meth:`ack` itself: the arbiter and
the actions end their step on the message that triggers it (the step's motivation, the
step's decision), so one phase holds a whole chain: dopamine → arbiter → actions.

Every service publishes a :class:`~minibus.bus.schemas.Health` heartbeat on
``health/<name>`` every ``health_period`` seconds and answers queries there.

Trust: before a handler sees a message the bus has checked it against the robot's
``trust:`` bounds (:mod:`minibus.bus.trust`): payload size, finite bounded values, and a step
within ``step_window`` of this service's current step (:meth:`current_step`, the last
tick it took), ticks included, so one forged far-future step cannot stall a service.
It also answers queries on ``topics/<name>`` with what it subscribes to and publishes
(:mod:`minibus.observe.graph`).
"""

from __future__ import annotations

import asyncio
import inspect
import os
import socket
import time
from collections import deque
from dataclasses import dataclass, field, replace
from enum import IntEnum
from typing import Any, Callable, ClassVar

from pydantic import BaseModel, ConfigDict, ValidationError

from minibus.bus import Bus, BusSettings, Policy
from minibus.errors import ConfigError, format_validation_error
from minibus.bus.keys import Keys
from minibus.log import get_logger
from minibus.bus.schemas import Health, Message, ServiceTopics, Tick, TickAck, Vocabulary
from minibus.bus.trust import TrustSettings, guard


class Phase(IntEnum):
    """The phases of one step, in the order the clock ticks them (see minibus.run.clock).

    A phase is ticked only if some service works in it: with the default services FEEL,
    DECIDE and ACT name their stage of the step (docs/runtime.md) but are not ticked —
    homeostasis shares PERCEIVE, and the arbiter and the actions are chained in VALUE."""

    WORLD = 0  #: the simulated world and user act (mock side only)
    SENSE = 1  #: hardware adapters publish their readings
    PERCEIVE = 2  #: perception turns readings into stimuli and feedback; user profiles
    FEEL = 3  #: internal processes (homeostasis runs in PERCEIVE: it is independent of it)
    VALUE = 4  #: the dopamine engine steps and publishes motivations
    DECIDE = 5  #: the arbiter decides and commands actions
    ACT = 6  #: actions run, report their effect, ask for what they need
    EXPRESS = 7  #: expression and idle-motion managers (not stepped) drive the actuators


class NoParams(BaseModel):
    model_config = ConfigDict(extra="forbid")


@dataclass(frozen=True)
class NoSettings:
    """The settings of a service that needs nothing of the robot spec."""


@dataclass
class ServiceContext:
    """What a service is given: its name, the robot, its params, the vocabulary, the bus's
    trust bounds and ``settings``: its own typed settings, narrowed from the robot spec by
    its class (:meth:`Service.narrow`). Never the spec or the raw config.

    Build one for a class with :meth:`of`. A tool or test may hand ``settings`` the whole
    validated :class:`~minibus.config.spec.RobotSpec` instead (or leave it ``None``: an empty
    config's spec): the base class narrows it before the service's own ``__init__`` reads
    anything, and keeps only the narrowed settings."""

    name: str
    robot_id: str = "mini"
    params: dict[str, Any] = field(default_factory=dict)
    bus: BusSettings = field(default_factory=BusSettings)
    vocabulary: Vocabulary = field(default_factory=Vocabulary)
    settings: Any = None  # the class's narrowed settings (see above)
    trust: TrustSettings = field(default_factory=TrustSettings)  # the robot's ``trust:`` bounds
    restarts: int = 0
    health_period: float = 1.0
    phase: int | None = None  # the phase of each step this service works in (default: class's)
    seed: int = 0  # the run's seed; a service derives its own generator with rng()
    run: dict[str, Any] = field(default_factory=dict)  # run options: model, state_dir, sim

    @classmethod
    def of(cls, service: type["Service"], spec, name: str, params: dict[str, Any] | None = None,
           **kw: Any) -> "ServiceContext":
        """A context for ``service`` on the validated robot ``spec``: the class's narrowed
        settings, the spec's vocabulary and trust bounds (``kw`` may set the others)."""
        params = params if params is not None else {}
        kw.setdefault("vocabulary", spec.vocabulary)
        kw.setdefault("trust", spec.runtime.trust)
        return cls(name=name, params=params, settings=service.settings_of(spec, name, params), **kw)


@dataclass(frozen=True)
class Topics:
    """The key expressions one service uses, by what it does on them (see :meth:`Service.topics`)."""

    publishes: tuple[str, ...]
    subscribes: tuple[str, ...]
    queryables: tuple[str, ...]
    tokens: tuple[str, ...]


@dataclass(frozen=True)
class Sub:
    """A subscription a service declares in :meth:`Service.subscriptions`."""

    key: str
    model: type[Message]
    handler: Callable[[Any], Any]
    policy: Policy = Policy.FIFO
    maxsize: int | None = None
    with_key: bool = False


class Service:
    """Base of every Minibus service. See the module docstring for the lifecycle."""

    Params: ClassVar[type[BaseModel]] = NoParams
    #: the type of what :meth:`narrow` returns: this class's settings from the robot spec
    Settings: ClassVar[type] = NoSettings
    #: what the robot spec checks this service's params against: "sensor" (params.device),
    #: "actuator" (params.kind), "action" (params.action), "inputs" (publishes every
    #: device's readings: a replay); None: nothing
    spec_role: ClassVar[str | None] = None
    stepped: ClassVar[bool] = False
    ack_after_tick: ClassVar[bool] = True
    phase: int = 0  #: the phase of each step this service works in (config may override)

    def __init__(self, ctx: ServiceContext) -> None:
        self.params = self.validate_params(ctx.name, ctx.params)
        if ctx.settings is None or _is_spec(ctx.settings):  # a tool's or test's context: narrow it here
            from minibus.config.spec import spec_of

            spec = ctx.settings if ctx.settings is not None else spec_of({})
            ctx = replace(ctx, settings=self._narrowed(spec, ctx.name, self.params), trust=spec.runtime.trust)
        if not isinstance(ctx.settings, self.Settings):
            raise ConfigError(f"service {ctx.name!r}: given {type(ctx.settings).__name__}, not its own "
                              f"{self.Settings.__name__}")
        self.ctx = ctx
        self.name = ctx.name
        self.settings = ctx.settings  #: what this class took from the robot spec (narrow), no more
        self.trust: TrustSettings = ctx.trust
        self.log = get_logger(service=ctx.name, robot_id=ctx.robot_id)
        self.keys = Keys(ctx.robot_id)
        self._checked_keys: set[str] = set()  # keys published so far, checked against publications()
        self.bus: Bus | None = None
        self.started_at = time.time()
        self.run_state = "starting"
        self.last_step = -1
        self.acked_step = -1  # the last step acknowledged (a re-sent tick is re-acked only up to it)
        if ctx.phase is not None:
            self.phase = ctx.phase
        self._heartbeat: asyncio.Task | None = None
        self.exit_error: str | None = None  #: set by on_stop when the service's work was lost
        self._ack_key: str | None = None
        #: set by the runner of a group process: this service's acknowledgements go out as
        #: one with those of the group's other services that finish the same phase together
        self.group_acks: Any = None
        self._pid: int | None = None
        self._host: str | None = None

    # -- what a service takes from the robot spec -----------------------------------------
    @classmethod
    def narrow(cls, spec, params: BaseModel) -> Any:
        """This class's own settings (an instance of ``Settings``, frozen), taken from the
        validated robot ``spec`` (:class:`~minibus.config.spec.RobotSpec`) and this service's
        validated ``params``; a ValueError (the service's ConfigError, named) when the spec
        cannot serve them. The service is given these and the vocabulary, never the spec."""
        return NoSettings()

    @classmethod
    def validate_params(cls, name: str, params: dict[str, Any]) -> BaseModel:
        """``params`` as this class's ``Params``; a one-line ConfigError if invalid."""
        try:
            return cls.Params.model_validate(params)
        except ValidationError as exc:
            raise ConfigError(f"service {name!r}: invalid params: {_first_error(exc)}") from None

    @classmethod
    def settings_of(cls, spec, name: str, params: dict[str, Any]) -> Any:
        """The settings a service ``name`` of this class with raw ``params`` is given."""
        return cls._narrowed(spec, name, cls.validate_params(name, params))

    @classmethod
    def _narrowed(cls, spec, name: str, params: BaseModel) -> Any:
        try:
            return cls.narrow(spec, params)
        except ValueError as exc:
            raise ConfigError(f"service {name!r}: {exc}") from None

    # -- hooks for subclasses ------------------------------------------------------------
    @classmethod
    def config_problems(cls, params: BaseModel, spec) -> list[tuple[str, str]]:
        """What the robot spec must refuse at load in this service's validated ``params``
        beyond their model (files they name and the names in them), as ``(path under
        params, message)``: the same checks the service would fail on at start, made once,
        before any child process runs."""
        return []

    def subscriptions(self) -> list[Sub]:
        """The messages this service handles (besides clock ticks)."""
        return []

    def publications(self) -> list[str]:
        """The key expressions this service publishes on (besides its health and acks)."""
        return []

    def topics(self) -> Topics:
        """Every key this service publishes, subscribes to, answers queries on or holds a
        liveliness token on; no I/O (valid right after ``__init__``)."""
        subscribes = [sub.key for sub in self.subscriptions()]
        if self.on_tick is not None:
            subscribes.append(self.keys.clock_tick(self.phase))
        return Topics(publishes=(*self.publications(), self.keys.health(self.name), self.keys.clock_ack(self.name)),
                      subscribes=tuple(subscribes), queryables=(self.keys.health(self.name), self.keys.topics(self.name)),
                      tokens=(self.keys.alive(self.name),))

    async def on_start(self) -> None:
        """Called once subscriptions are open; no handler runs until it returns (messages
        that arrive meanwhile are held, in order, and handled right after)."""

    async def on_stop(self) -> None:
        """Called before the bus is closed: flush, checkpoint, release devices."""

    on_tick: Callable[[Tick], Any] | None = None  # defined by clock-driven subclasses

    def on_repeat(self, tick: Tick) -> None:
        """A tick of a step this service already started came again (the clock re-sends a
        tick whose acknowledgements are missing, e.g. after a restart downstream). A
        service whose step feeds a chain (it publishes what the next service's step
        waits for) publishes that again here."""

    # -- lifecycle -------------------------------------------------------------------------
    async def start(self, bus: Bus) -> None:
        self.bus = bus
        self.keys = bus.keys
        self._pid, self._host = os.getpid(), socket.gethostname()  # for every heartbeat
        self.log = self.log.bind(pid=self._pid)
        bus.max_payload = self.trust.max_payload
        bus.guard = guard(self.trust, self.current_step)  # trust.check, its lookups done once per class
        await bus.start()
        bus.declare_queryable(self.keys.health(self.name), self.health)
        bus.declare_queryable(self.keys.topics(self.name), self.topics_report)
        gate = _StartGate(bus, self.log)  # what arrives during on_start waits for it, in order
        for sub in self.subscriptions():
            gate.subscribe(sub.key, sub.model, sub.handler, policy=sub.policy, maxsize=sub.maxsize,
                           with_key=sub.with_key)
        if self.on_tick is not None:
            gate.subscribe(self.keys.clock_tick(self.phase), Tick, self._tick, policy=Policy.FIFO)
        await self.on_start()
        await gate.open()
        bus.declare_token(self.keys.alive(self.name))
        self.run_state = "running"
        self._heartbeat = asyncio.get_running_loop().create_task(self._beat(), name=f"{self.name}-health")
        self.log.info("service_started")

    async def stop(self) -> None:
        self.run_state = "stopping"
        if self._heartbeat is not None:
            self._heartbeat.cancel()
            try:
                await self._heartbeat
            except asyncio.CancelledError:
                pass
        try:
            await self.on_stop()
        finally:
            if self.bus is not None:
                await self.bus.close()
            self.log.info("service_stopped")

    # -- helpers ---------------------------------------------------------------------------
    def current_step(self) -> int | None:
        """The clock step this service is at (``None`` before its first tick: anything goes)."""
        return self.last_step if self.last_step >= 0 else None

    def ahead_of_clock(self, step: int) -> bool:
        """``step`` is past the step after this service's last tick: no clock said so yet
        (the message that starts a step follows its tick), so it is a forgery."""
        return self.last_step >= 0 and step > self.last_step + 1

    def reject(self, key: str, msg: Message, reason: str) -> None:
        """Refuse a valid message a handler found implausible (e.g. over its rate): counted."""
        self.bus.reject(key, type(msg).__name__, reason)

    def publish(self, key: str, msg: Message) -> None:
        if key not in self._checked_keys:
            self._check_declared(key)
        self.bus.publish(key, msg)

    def _check_declared(self, key: str) -> None:
        """Warn once per key published without being declared in :meth:`publications`:
        on a secured robot the router drops it (the ACL is derived from the declarations)."""
        import zenoh

        self._checked_keys.add(key)
        if not any(zenoh.KeyExpr(declared).includes(zenoh.KeyExpr(key)) for declared in self.topics().publishes):
            self.log.warning("publish_undeclared", key=key,
                             hint="add it to publications(): a secured router drops it")

    def ack(self, step: int) -> None:
        """Tell the lock-step clock this service has finished its phase of ``step``."""
        if self.group_acks is not None:  # one acknowledgement for the group's services (runner.GroupAcks)
            self.group_acks.add(self, int(step))
        else:
            self.publish_ack(int(step))
        if step > self.acked_step:
            self.acked_step = step

    def publish_ack(self, step: int, also: tuple[str, ...] = ()) -> None:
        """Publish the acknowledgement of ``step`` for this service (and ``also`` those
        services of its process that finished the same phase of it)."""
        if self._ack_key is None:
            self._ack_key = self.keys.clock_ack(self.name)
        # validated as it is built (pydantic-core: quicker than model_construct's Python)
        self.bus.publish(self._ack_key, TickAck(service=self.name, step=step, phase=int(self.phase), also=also))

    def rng(self, salt: str = ""):
        """A numpy generator seeded by the run's seed, this service's name and ``salt``."""
        import zlib

        import numpy as np

        return np.random.default_rng([self.ctx.seed, zlib.crc32(f"{self.name}/{salt}".encode())])

    def health(self) -> Health:
        s = self.bus.stats if self.bus else None
        return Health(
            service=self.name, pid=self._pid or os.getpid(), host=self._host or socket.gethostname(),
            started_at=self.started_at,
            uptime=max(0.0, time.time() - self.started_at), msgs_in=s.msgs_in if s else 0,
            msgs_out=s.msgs_out if s else 0, rejected=s.rejected if s else 0, dropped=s.dropped if s else 0,
            errors=s.errors if s else 0,
            restarts=self.ctx.restarts, state=self.run_state)

    def topics_report(self) -> ServiceTopics:
        """What this service subscribes to and publishes (``topics/<name>``, for ``minibus graph``)."""
        from minibus.observe.graph import describe

        return describe(self)

    def _tick(self, tick: Tick):
        """Handle a tick (a sync handler, so the bus hands a tick over at once; an async
        ``on_tick`` is returned as an awaitable that the bus awaits in turn)."""
        if tick.phase != self.phase:
            return None
        if tick.step <= self.last_step:  # a re-sent tick: ack again if that step is done
            self.on_repeat(tick)
            if self.stepped and tick.step <= self.acked_step:
                self.ack(tick.step)
            return None
        self.last_step = tick.step
        try:
            result = self.on_tick(tick)
        except Exception:  # noqa: BLE001 - counted; the step still ends, so a run never hangs on it
            self._tick_failed(tick)
            result = None
        if asyncio.iscoroutine(result):
            return self._end_tick(tick, result)
        if self.stepped and self.ack_after_tick:
            self.ack(tick.step)
        return None

    async def _end_tick(self, tick: Tick, result) -> None:
        try:
            await result
        except asyncio.CancelledError:
            raise
        except Exception:  # noqa: BLE001 - counted; the step still ends
            self._tick_failed(tick)
        if self.stepped and self.ack_after_tick:
            self.ack(tick.step)

    def _tick_failed(self, tick: Tick) -> None:
        self.bus.stats.errors += 1
        self.log.exception("tick_failed", step=tick.step, phase=tick.phase)

    async def _beat(self) -> None:
        while True:
            await asyncio.sleep(self.ctx.health_period)
            key = self.keys.health(self.name)
            if self.bus.wants(key):  # in one process with no one listening: nothing to build
                self.bus.publish(key, self.health())


class _StartGate:
    """Holds the messages a service receives while its ``on_start`` runs, then hands them
    to their handlers in arrival order, before any later message.

    The subscriptions are declared before ``on_start`` (nothing published meanwhile is
    lost, a tick included: its acknowledgement only comes later, and the lock-step clock
    waits for it), but each is declared with a stand-in handler that only queues. Queues
    are bounded like the bus's own: per subscription, ``latest`` keeps the newest message
    and ``fifo`` keeps ``maxsize`` and drops newer ones (counted in ``dropped``).
    :meth:`open` runs the held messages, then puts the real handlers in place: from then
    on the bus calls them directly, at no cost per message."""

    def __init__(self, bus: Bus, log) -> None:
        self.bus, self.log = bus, log
        self.held: deque[list] = deque()  # [slot, args]; a superseded entry's slot is None
        self.slots: list[_Slot] = []

    def subscribe(self, key: str, model: type[Message], handler: Callable[..., Any], *, policy: Policy,
                  maxsize: int | None = None, with_key: bool = False) -> None:
        slot = _Slot(key, handler)
        if inspect.iscoroutinefunction(handler):  # the same kind of callable: the bus treats it alike
            async def held(*args: Any) -> None:
                if slot.open:  # a bus that kept this stand-in after open()
                    return await handler(*args)
                self.hold(slot, args)
        else:
            def held(*args: Any) -> Any:
                if slot.open:
                    return handler(*args)
                self.hold(slot, args)
        slot.sub = self.bus.subscribe(key, model, held, policy=policy, maxsize=maxsize, with_key=with_key)
        self.slots.append(slot)

    def hold(self, slot: "_Slot", args: tuple) -> None:
        sub = slot.sub
        if sub.policy is Policy.LATEST and slot.last is not None:
            slot.last[0] = None  # superseded: only the newest waits
            slot.count -= 1
            self.bus.stats.dropped += 1
        elif sub.policy is Policy.FIFO and slot.count >= sub.maxsize:
            self.bus.stats.dropped += 1
            if not slot.overflowed:
                slot.overflowed = True
                self.log.warning("queue_overflow", key=slot.key, maxsize=sub.maxsize, during="on_start")
            return
        entry = slot.last = [slot, args]
        slot.count += 1
        self.held.append(entry)

    async def open(self) -> None:
        """Run every held message (and those arriving meanwhile), then hand over."""
        held = self.held
        while held:
            slot, args = held.popleft()
            if slot is None:
                continue
            slot.count -= 1
            if slot.last is not None and slot.last[1] is args:
                slot.last = None
            try:
                result = slot.handler(*args)
                if result is not None and inspect.isawaitable(result):
                    await result
            except asyncio.CancelledError:
                raise
            except Exception:  # noqa: BLE001 - as on the bus: a failing handler must not kill the service
                self.bus.handler_failed(slot.key, slot.sub.key)
        for slot in self.slots:  # nothing is held and nothing runs: the bus calls the handlers now
            slot.open = True
            slot.sub.handler = slot.handler
            slot.sub.is_async = inspect.iscoroutinefunction(slot.handler)


class _Slot:
    """One gated subscription: its real handler and what it holds."""

    __slots__ = ("key", "handler", "sub", "last", "count", "overflowed", "open")

    def __init__(self, key: str, handler: Callable[..., Any]) -> None:
        self.key, self.handler = key, handler
        self.sub: Any = None
        self.last: list | None = None
        self.count = 0
        self.overflowed = False
        self.open = False


def _is_spec(obj: Any) -> bool:
    from minibus.config.spec import RobotSpec

    return isinstance(obj, RobotSpec)


def _first_error(exc: ValidationError) -> str:
    return format_validation_error(exc, first=True)
