"""The service base class: what a service author writes, and nothing of how it is run.

A service declares a ``Config`` (its ``params:``, and what it needs of the robot spec),
an optional ``phase`` of the step, its subscriptions (``Sub`` with a ``QoS`` preset) and
publications (``Pub``), and handlers; it calls ``self.publish``, reads ``self.config``,
``self.clock``, ``self.log`` and ``self.rng``; ``on_start``/``on_stop`` open and release
what it holds. Which process runs it, whether its acknowledgements go out alone or with a
group's, and on which session, is the runner's business (:mod:`minibus.run.runner`).

Inputs: a :class:`ServiceContext` (built by a runner, :meth:`Service.configure` making its
settings) and, at :meth:`Service.start`, a started bus. Outputs: what it publishes, a
``health/<name>`` heartbeat and queryable, ``topics/<name>`` (:mod:`minibus.observe.graph`), and
a clock acknowledgement per step when it has a phase. Failures: invalid params or a spec
the service cannot serve are a one-line ConfigError at configure time; a failing handler
or step is counted and logged, never fatal; untrusted input is rejected at the edge.
"""

from __future__ import annotations

import asyncio
import inspect
import os
import socket
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any, ClassVar

from pydantic import ValidationError

from minibus.bus import Bus, Policy
from minibus.bus.keys import Keys
from minibus.bus.schemas import Health, Message, ServiceTopics, Tick, TickAck
from minibus.bus.trust import RateLimiter, TrustSettings, guard
from minibus.errors import ConfigError, format_validation_error
from minibus.log import get_logger
from minibus.service.config import ServiceConfig, ServiceContext
from minibus.service.declare import Phase, Pub, Sub, Topics
from minibus.service.gate import _StartGate


class ServiceClock:
    """The robot's clock as a service sees it, the same API in simulation and real time.

    ``sim``: the last tick was a simulation's (False before any tick); ``step`` and
    ``t``: the last tick's step (-1 before any) and robot time; :meth:`now`: seconds to
    count time in: the step's time in a simulation (so a seeded run is the same run),
    the monotonic wall clock in real time."""

    __slots__ = ("sim", "step", "t")

    def __init__(self) -> None:
        self.sim, self.step, self.t = False, -1, 0.0

    def now(self) -> float:
        return self.t if self.sim else time.monotonic()

    def at(self, tick: Tick) -> None:
        self.sim, self.step, self.t = tick.mode == "sim", tick.step, tick.t


class WorkLost(Exception):
    """Raised by ``on_stop`` when the service could not keep its work (e.g. its last
    checkpoint failed): the service still stops, and its run ends in failure saying why."""


class Service:
    """Base of every Minibus service.

    Hooks, in the order they are called (py_trees style: when, and what to do there):

    - ``Config.from_spec``: at load; validate, take what is needed of the spec.
    - ``__init__(ctx)``: once, when built; set up state from ``self.config``; no I/O.
    - ``on_start()``: subscriptions are open, no handler runs until it returns; open
      devices and files, load models. Raising stops the service (a ConfigError or
      UserError: no restart).
    - handlers (``Sub``): each message, one at a time, in arrival order; do not block.
    - ``on_tick(tick)``: with a ``phase``, each step's tick of that phase; do the step's
      work and publish; the step is acknowledged when it returns (async: when it ends),
      unless a ``QoS.STEP`` subscription ends it.
    - ``on_repeat(step)``: the clock re-sent a step this service already did (something
      downstream missed it); publish again what the next service's step waits for.
    - ``on_stop()``: before the bus closes; flush, checkpoint, release devices; raise
      :class:`WorkLost` if the work could not be kept.
    """

    Config: ClassVar[type[ServiceConfig]] = ServiceConfig
    #: the phase of each step the clock ticks this service in; None: never ticked
    phase: ClassVar[Phase | int | None] = None

    def __init__(self, ctx: ServiceContext) -> None:
        config = ctx.settings if ctx.settings is not None else type(self).configure(None, ctx.name, {})
        if not isinstance(config, self.Config):
            raise ConfigError(
                f"service {ctx.name!r}: given a {type(config).__name__}, not its own {self.Config.__qualname__}"
            )
        self.ctx = replace(ctx, settings=config)
        self.name = ctx.name
        self.config = config  #: this service's Config: its params and what it took from the spec
        self.trust: TrustSettings = ctx.trust
        self.log = get_logger(service=ctx.name, robot_id=ctx.robot_id)
        self.keys = Keys(ctx.robot_id)
        self.clock = ServiceClock()  #: the robot's clock (now(), sim, step, t)
        self._checked_keys: set[str] = set()  # keys published so far, checked against publications()
        self.bus: Bus | None = None
        self.started_at = time.time()
        self.run_state = "starting"
        self.last_step = -1
        self.acked_step = -1  # the last step acknowledged (a re-sent tick is re-acked only up to it)
        if ctx.phase is not None:
            self.phase = ctx.phase
        #: the clock waits for this service's acknowledgement of each step
        self.stepped = (
            ctx.stepped if ctx.stepped is not None else (self.phase is not None and self.phase != Phase.EXPRESS)
        )
        self._heartbeat: asyncio.Task | None = None
        self.lost: str | None = None  #: why on_stop could not keep the work (WorkLost), for the runner
        self._ack_key: str | None = None
        self._acks: Callable[[Service, int], None] | None = None  # the runner's (a group's), else alone
        self._chained: bool | None = None  # a QoS.STEP subscription ends the step (known at start)
        self._pid: int | None = None
        self._host: str | None = None

    @property
    def sim(self) -> bool:
        """The robot runs lock-stepped in simulation (the last tick said so)."""
        return self.clock.sim

    # -- what runners call -------------------------------------------------------------------
    @classmethod
    def configure(cls, spec: Any, name: str, params: dict[str, Any]) -> ServiceConfig:
        """This class's config for a service ``name`` with ``params`` on ``spec`` (see
        :meth:`ServiceConfig.from_spec`); a one-line ConfigError naming the service."""
        given = sorted(cls.Config.derived_fields() & set(params or {}))
        if given:
            raise ConfigError(f"service {name!r}: invalid params: {given[0]}: unknown key")
        try:
            return cls.Config.from_spec(spec, dict(params or {}))
        except ValidationError as exc:
            raise ConfigError(f"service {name!r}: invalid params: {format_validation_error(exc, first=True)}") from None
        except ValueError as exc:
            raise ConfigError(f"service {name!r}: {exc.args[-1] if exc.args else exc}") from None

    # -- declarations ----------------------------------------------------------------------
    def subscriptions(self) -> list[Sub]:
        """What this service hears (ticks are the base's, from ``phase``)."""
        return []

    def publications(self) -> list[Pub]:
        """What this service publishes (besides its health and acknowledgements)."""
        return []

    def topics(self) -> Topics:
        """Every key this service publishes, subscribes to, answers queries on or holds a
        liveliness token on; no I/O (valid right after ``__init__``)."""
        subscribes = [sub.key for sub in self.subscriptions()]
        if self.phase is not None:
            subscribes.append(self.keys.clock_tick(self.phase))
        publishes = (*(p.key for p in self.publications()), self.keys.health(self.name), self.keys.clock_ack(self.name))
        return Topics(
            publishes=publishes,
            subscribes=tuple(subscribes),
            queryables=(self.keys.health(self.name), self.keys.topics(self.name)),
            tokens=(self.keys.alive(self.name),),
        )

    # -- hooks (see the class docstring) -------------------------------------------------------
    async def on_start(self) -> None:
        """Subscriptions are open; no handler runs until this returns."""

    async def on_stop(self) -> None:
        """Before the bus closes: flush, checkpoint, release devices."""

    on_tick: Callable[[Tick], Any] | None = None  #: defined by a service with work of its own each step

    def on_repeat(self, step: int) -> None:
        """The clock re-sent ``step``, which this service already did."""

    # -- what a service calls ------------------------------------------------------------------
    def publish(self, key: str, msg: Message) -> None:
        if key not in self._checked_keys:
            self._check_declared(key)
        self.bus.publish(key, msg)

    def rng(self, salt: str = ""):
        """A numpy generator seeded by the run's seed, this service's name and ``salt``."""
        import zlib

        import numpy as np

        return np.random.default_rng([self.ctx.seed, zlib.crc32(f"{self.name}/{salt}".encode())])

    # -- lifecycle (the runner's) ------------------------------------------------------------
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
        subs = self.subscriptions()
        self._chained = any(sub.qos.ends_step for sub in subs)
        for sub in subs:
            gate.subscribe(
                sub.key,
                sub.model,
                self._handler(sub),
                policy=sub.qos.policy,
                maxsize=sub.qos.depth,
                with_key=_wants_key(sub.handler),
            )
        if self.phase is not None:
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
        except WorkLost as exc:
            self.lost = str(exc)
        finally:
            if self.bus is not None:
                await self.bus.close()
            self.log.info("service_stopped")

    def current_step(self) -> int | None:
        """The clock step this service is at (``None`` before its first tick: anything goes)."""
        return self.last_step if self.last_step >= 0 else None

    def ack(self, step: int) -> None:
        """Tell the lock-step clock this service has finished its phase of ``step``."""
        if self._acks is not None:  # the runner's: one acknowledgement for a group's services
            self._acks(self, int(step))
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

    def health(self) -> Health:
        s = self.bus.stats if self.bus else None
        return Health(
            service=self.name,
            pid=self._pid or os.getpid(),
            host=self._host or socket.gethostname(),
            started_at=self.started_at,
            uptime=max(0.0, time.time() - self.started_at),
            msgs_in=s.msgs_in if s else 0,
            msgs_out=s.msgs_out if s else 0,
            rejected=s.rejected if s else 0,
            dropped=s.dropped if s else 0,
            errors=s.errors if s else 0,
            restarts=self.ctx.restarts,
            state=self.run_state,
        )

    def topics_report(self) -> ServiceTopics:
        """What this service subscribes to and publishes (``topics/<name>``, for ``minibus graph``)."""
        from minibus.observe.graph import describe

        return describe(self)

    # -- internals ---------------------------------------------------------------------------
    def _check_declared(self, key: str) -> None:
        """Warn once per key published without being declared in :meth:`publications`:
        on a secured robot the router drops it (the ACL is derived from the declarations)."""
        import zenoh

        self._checked_keys.add(key)
        if not any(zenoh.KeyExpr(declared).includes(zenoh.KeyExpr(key)) for declared in self.topics().publishes):
            self.log.warning("publish_undeclared", key=key, hint="add it to publications(): a secured router drops it")

    def _reject(self, key: str, msg: Message, reason: str) -> None:
        self.bus.reject(key, type(msg).__name__, reason)

    def _handler(self, sub: Sub) -> Callable[..., Any]:
        """``sub``'s handler behind what its QoS admits (rate, step), or itself."""
        handler = sub.handler
        if sub.qos.ends_step:
            handler = self._step_ending(sub.key, handler)
        if sub.qos.rate is not None:
            handler = self._rate_limited(sub.key, sub.qos.rate, handler)
        if sub.qos.ends_step:
            handler = self._ticked_only(sub.key, handler)
        return handler

    def _ticked_only(self, key: str, handler: Callable[..., Any]) -> Callable[..., Any]:
        def ticked(msg: Any, *rest: Any) -> Any:
            step = msg.step
            if self.last_step >= 0 and step > self.last_step + 1:  # its tick comes first: a forgery
                self._reject(key, msg, f"step {step} not ticked yet (at {self.last_step})")
                return None
            return handler(msg, *rest)

        return ticked

    def _rate_limited(self, key: str, rate: str, handler: Callable[..., Any]) -> Callable[..., Any]:
        t = self.trust
        per_second = getattr(t, f"{rate}_rate")
        limiter = RateLimiter(per_second, getattr(t, f"{rate}_burst"), t.max_sources)
        what = {"stimulus": "stimuli", "feedback": "feedback messages", "preview": "previews"}.get(rate, rate)

        def limited(msg: Any, *rest: Any) -> Any:
            source = getattr(msg, "source", None)
            if (
                getattr(msg, "preview", True)
                and source != self.name
                and not limiter.allow(source or rate, self.clock.now())
            ):
                self._reject(
                    key,
                    msg,
                    f"source {source!r} over {per_second:g} {what}/s"
                    if source is not None
                    else f"{what} over {per_second:g}/s",
                )
                return None
            return handler(msg, *rest)

        return limited

    def _step_ending(self, key: str, handler: Callable[..., Any]) -> Callable[..., Any]:
        def step_message(msg: Any, *rest: Any) -> Any:
            if getattr(msg, "preview", False):
                return handler(msg, *rest)
            step = msg.step
            if step <= self.acked_step:  # the clock re-sent the step: publish again, acknowledge again
                self.on_repeat(step)
                self.ack(step)
                return None
            result = handler(msg, *rest)
            if result is not None and inspect.isawaitable(result):
                return self._ack_after(result, step)
            self.ack(step)
            return None

        return step_message

    async def _ack_after(self, result: Any, step: int) -> None:
        try:
            await result
        finally:
            self.ack(step)

    def _tick(self, tick: Tick):
        """Handle a tick (a sync handler, so the bus hands a tick over at once; an async
        ``on_tick`` is returned as an awaitable that the bus awaits in turn)."""
        if tick.phase != self.phase:
            return None
        if tick.step <= self.last_step:  # a re-sent tick: ack again if that step is done
            if not self._chained:  # a chained step is repeated by its message (QoS.STEP)
                self.on_repeat(tick.step)
            if self.stepped and tick.step <= self.acked_step:
                self.ack(tick.step)
            return None
        self.last_step = tick.step
        self.clock.at(tick)
        result = None
        if self.on_tick is not None:
            try:
                result = self.on_tick(tick)
            except Exception:  # noqa: BLE001 - counted; the step still ends, so a run never hangs on it
                self._tick_failed(tick)
                result = None
        if asyncio.iscoroutine(result):
            return self._end_tick(tick, result)
        if self.stepped and not self._chained:
            self.ack(tick.step)
        return None

    async def _end_tick(self, tick: Tick, result) -> None:
        try:
            await result
        except asyncio.CancelledError:
            raise
        except Exception:  # noqa: BLE001 - counted; the step still ends
            self._tick_failed(tick)
        if self.stepped and not self._chained:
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


def _wants_key(handler: Callable[..., Any]) -> bool:
    """The handler takes the message's key (a parameter named ``key``)."""
    try:
        return "key" in inspect.signature(handler).parameters
    except (TypeError, ValueError):
        return False
