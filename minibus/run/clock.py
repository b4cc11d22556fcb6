"""The clock service: drives every clock-driven service in ``dt`` steps.

A step is ticked phase by phase (``wait_for``: phase -> the stepped services that work in
it), each phase's tick once the previous phase's services have acknowledged, so every
phase sees what the earlier phases of the step published. Simulation mode is
lock-stepped; real-time mode starts a step every ``period`` wall seconds (see
:class:`Clock` for both modes and the resend rules). Tick ``n`` carries ``t = n * dt``.

Subscribes: ``clock/ack/*`` (``TickAck``: one service's, or one for the services of a
group process that finished the same phase together, ``service`` and ``also``),
``alive/*`` (liveliness).
Publishes: ``clock/tick/<phase>`` (``Tick``): a service hears only its own phase.
State: the step counter. Failure (sim): a service that never comes up within
``startup_timeout``, or a tick unacknowledged after ``max_resends`` resends, stops the
clock (``finished`` is set with ``error`` naming the services)."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from typing import Literal

from pydantic import Field

from minibus.bus import waiting
from minibus.bus.schemas import Tick, TickAck
from minibus.config.runtime import ClockSettings
from minibus.service import Pub, QoS, Service, ServiceConfig, Sub


class Clock(Service):
    """Publishes ticks; in sim mode waits for every stepped service's acknowledgement.

    Phases: ``wait_for`` maps each phase to the stepped services that work in it (a plain
    list means phase 0), and the clock publishes ``Tick(step=n, phase=p)`` for each phase
    in order, waiting for the acknowledgements of that phase's services before the next
    phase. Because each service acknowledges after it has published, and Zenoh delivers in
    order along the way, every phase sees what the earlier phases of the step published: a
    stimulus perceived in step ``n`` is decided on in step ``n``, the same way in both modes.
    The clock counts, and names when they are missing, services (a group's ``TickAck``
    counts for its ``service`` and each of ``also``).

    Simulation mode is lock-stepped: it first waits until every service in ``wait_for`` is
    alive (up to ``startup_timeout``, else the run fails), then steps as fast as the
    acknowledgements come. A tick whose acknowledgements do not all arrive within
    ``ack_timeout`` is published again (a restarted service picks it up; services that
    already did that step acknowledge again without redoing it), so a run never hangs on a
    lost message; after ``max_resends`` the run fails with an error naming the services
    that never answered.

    Real-time mode waits up to ``startup_timeout`` for the stepped services too (then
    starts without the missing ones), then starts a step every ``period`` wall seconds (on
    the loop's monotonic clock, so it does not drift) and waits for each phase at most
    ``ack_timeout`` (and never past the step's period), then moves on: a dead service does
    not stop the robot.
    """

    class Config(ClockSettings, ServiceConfig):
        """The robot's ``clock:`` section (:class:`~minibus.config.runtime.ClockSettings`) and how
        this run steps, as the runner says."""

        dt: float = Field(1.0, gt=0, description="simulated seconds per step")
        mode: Literal["realtime", "sim"] = "realtime"
        period: float | None = Field(None, gt=0, description="wall seconds per tick in real time (default dt)")
        steps: int | None = Field(None, ge=1, description="stop after this many steps (sim: required)")
        wait_for: list[str] | dict[int, list[str]] = Field(
            default_factory=list, description="stepped services to wait for, per phase"
        )
        groups: list[list[str]] = Field(
            default_factory=list,
            description="services that share a process (and its session) and may "
            "acknowledge together: TickAck.also names only the sender's group",
        )

    def __init__(self, ctx) -> None:
        super().__init__(ctx)
        self.step = 0
        self.finished = asyncio.Event()
        self.error: str | None = None
        self._acks: dict[tuple[int, int], set[str]] = {}
        wait = self.config.wait_for
        self.phases: dict[int, set[str]] = (
            {int(p): set(names) for p, names in wait.items()} if isinstance(wait, dict) else {0: set(wait)}
        )
        self.phases = {p: self.phases[p] for p in sorted(self.phases)} or {0: set()}
        self.expected = set().union(*self.phases.values())
        #: service -> the other services of its group process (whom its TickAck.also may name)
        self._peers: dict[str, frozenset[str]] = {
            name: frozenset(group) - {name} for group in self.config.groups for name in group
        }
        self.refused_acks = 0  #: acknowledgements not counted (another's key, also outside the group)
        self._ack_event = asyncio.Event()
        self._alive: set[str] = set()
        self._alive_event = asyncio.Event()
        self._task: asyncio.Task | None = None
        self._stopping = False
        self.elapsed: float | None = None  # wall seconds the lock-stepped steps took
        self._started: float | None = None  # perf_counter when the lock-stepped run began
        self.phase_seconds: dict[int, float] = {}  # of which, per phase
        self.on_phase: Callable[[int, float], None] | None = None  # (phase, wall seconds) per phase of a step
        self._done: asyncio.Future | None = None  # sim: set when the lock-stepped run is over
        self._tick_out: Tick | None = None  # sim: the tick in flight

    def publications(self) -> list[Pub]:
        return [Pub(self.keys.clock_tick("*"), Tick)]

    def subscriptions(self) -> list[Sub]:
        return [Sub(self.keys.clock_ack("*"), TickAck, self.on_ack, QoS.ACKS)]

    async def on_start(self) -> None:
        self.bus.subscribe_liveliness(self.keys.alive("*"), self.on_alive)
        run = self._run_sim if self.config.mode == "sim" else self._run_realtime
        self._task = asyncio.get_running_loop().create_task(self._guard(run()), name="clock")

    async def on_stop(self) -> None:
        await self.halt()

    async def halt(self) -> None:
        """Tick no more (the run is stopping): the service itself stays up, so that what its
        last ticks set off can still be taken in (``minibus up --in-process`` stopped early)."""
        self._stopping = True  # the loops check it too: a stop never depends on one cancellation
        if self.elapsed is None and self._started is not None:  # stopped early: the steps' time until now
            self.elapsed = time.perf_counter() - self._started
        if self._task is not None:
            self._task.cancel()
            await asyncio.wait({self._task}, timeout=5.0)
        self.bus.discard_pending()  # ticks published but not yet sent must not go out after the stop

    def drop(self, names: set[str]) -> None:
        """Stop waiting for ``names`` (their group was given up): the robot runs on without them."""
        for phase in self.phases:
            self.phases[phase] -= names
        self.expected -= names
        self._ack_event.set()
        if self._done is not None:
            self._advance()
        self._alive_event.set()

    def current_step(self) -> int | None:
        return self.step

    def on_ack(self, ack: TickAck, key: str | None = None) -> None:
        # only the step being ticked can be acknowledged (an ack of a later step is a lie,
        # and keeping it would grow without bound), and only by a service it waits for,
        # on that service's own key (on a secured robot only it may publish there)
        if ack.step != self.step:
            return
        if key is not None and key.rpartition("/")[2] != ack.service:  # clock/ack/* : one segment
            self._refused("key", key, ack)
            return
        names = self.phases.get(ack.phase)
        if names is None:
            return
        got = self._acks.get((ack.step, ack.phase))
        if got is None:
            got = self._acks[(ack.step, ack.phase)] = set()
        if ack.service in names:
            got.add(ack.service)
        if ack.also:  # a group's one acknowledgement for several of its services: its own group only
            peers = self._peers.get(ack.service, frozenset())
            if not peers.issuperset(ack.also):
                self._refused("also", key, ack)
            for name in ack.also:
                if name in names and name in peers:
                    got.add(name)
        self._ack_event.set()
        # sim: the last ack of a phase sends the next tick (only then can the phase be
        # complete: got holds acks of its names only, so it has at least as many)
        if self._done is not None and len(got) >= len(names):
            self._advance()

    def _refused(self, why: str, key: str | None, ack: TickAck) -> None:
        """An acknowledgement on another service's key, or naming services outside the
        sender's group: not counted (logged 1st, 2nd, 4th...: a flood cannot drown the log)."""
        self.refused_acks += 1
        n = self.refused_acks
        if n & (n - 1) == 0:
            self.log.warning("ack_refused", why=why, key=key, service=ack.service, also=list(ack.also), count=n)

    def on_alive(self, key: str, alive: bool) -> None:
        name = self.keys.service_of(key, "alive")
        (self._alive.add if alive else self._alive.discard)(name)
        self._alive_event.set()

    def tick(self, phase: int = 0) -> Tick:
        return Tick(step=self.step, phase=phase, t=self.step * self.config.dt, dt=self.config.dt, mode=self.config.mode)

    def _acked(self, tick: Tick) -> bool:
        return self.phases[tick.phase] <= self._acks.get((tick.step, tick.phase), set())

    async def _guard(self, run) -> None:
        try:
            await run
        except asyncio.CancelledError:
            raise
        except Exception as exc:  # noqa: BLE001
            self.error = f"clock failed: {exc}"
            self.log.exception("clock_failed")
        finally:
            self.finished.set()

    async def _run_realtime(self) -> None:
        loop = asyncio.get_running_loop()
        period = self.config.period or self.config.dt
        expected = self.expected
        if not await self._wait(lambda: expected <= self._alive, self._alive_event, self.config.startup_timeout):
            self.log.warning("clock_starting_without", missing=sorted(expected - self._alive))
        start = loop.time()
        while not self._stopping and (self.config.steps is None or self.step < self.config.steps):
            step_end = start + (self.step + 1) * period
            for phase, names in self.phases.items():
                tick = self.tick(phase)
                phase_start = time.perf_counter()  # durations: not the loop's clock (uvloop's counts ms)
                self.publish(self.keys.clock_tick(tick.phase), tick)
                if names:
                    budget = min(self.config.ack_timeout, max(0.0, step_end - loop.time()))
                    if not await self._wait(lambda tick=tick: self._acked(tick), self._ack_event, budget):
                        missing = sorted(names - self._acks.get((tick.step, phase), set()))
                        self.log.warning("phase_not_acked", step=tick.step, phase=phase, missing=missing)
                if self.on_phase is not None:
                    self.on_phase(phase, time.perf_counter() - phase_start)
                self._acks.pop((tick.step, phase), None)
            self.step += 1
            await asyncio.sleep(max(0.0, step_end - loop.time()))

    async def _run_sim(self) -> None:
        expected = self.expected
        if not await self._wait(lambda: expected <= self._alive, self._alive_event, self.config.startup_timeout):
            missing = sorted(expected - self._alive)
            self.error = f"stepped services never came up: {', '.join(missing)}"
            self.log.error("clock_startup_timeout", missing=missing)
            return
        # Lock-stepped: the acknowledgement that completes a phase publishes the next tick
        # at once, in the handler that received it (:meth:`_advance`), so a phase costs no
        # wake-up of this task; the task only watches the deadline of the tick in flight,
        # re-sends it when its acknowledgements are late, and fails the run after
        # ``max_resends``.
        loop = asyncio.get_running_loop()
        self._steps = self.config.steps or 1
        self._order = list(self.phases)
        self._done = loop.create_future()
        started = self._started = time.perf_counter()  # durations: not the loop's clock (uvloop's counts ms)
        if self.step < self._steps and not self._stopping:
            self._pi = 0
            self._begin_phase(loop.time())
            self._advance()
        else:
            self._done.set_result(None)
        timeout = self.config.ack_timeout
        while not self._done.done():
            delay = self._sent_at + timeout - loop.time()
            if delay > 0:
                try:
                    async with asyncio.timeout(delay):  # see _wait: not wait_for
                        await asyncio.shield(self._done)
                except TimeoutError:
                    pass
                continue
            tick = self._tick_out
            waiting = sorted(self.phases[tick.phase] - self._acks.get((tick.step, tick.phase), set()))
            self.log.warning("tick_resent", step=tick.step, phase=tick.phase, waiting_for=waiting)
            self._attempt += 1
            if self._attempt > self.config.max_resends:
                self.error = (
                    f"step {tick.step} never completed: no acknowledgement from "
                    f"{', '.join(waiting)} after {self.config.max_resends} resends"
                )
                self._done.cancel()
                return
            self._sent_at = loop.time()
            self.publish(self.keys.clock_tick(tick.phase), tick)
        self._done = None
        self.elapsed = time.perf_counter() - started
        self.log.info(
            "clock_finished",
            steps=self.step,
            seconds=round(self.elapsed, 3),
            phases={p: round(x, 3) for p, x in self.phase_seconds.items()},
        )

    def _begin_phase(self, now: float) -> None:
        """Publish the tick of the current phase (sim)."""
        tick = self._tick_out = self.tick(self._order[self._pi])
        self._sent_at = now
        self._phase_start = time.perf_counter()
        self._attempt = 0
        self.publish(self.keys.clock_tick(tick.phase), tick)

    def _advance(self) -> None:
        """Move on while the phase in flight is acknowledged (sim): the next phase's tick,
        or the next step's, or the end of the run."""
        done = self._done
        if done is None or done.done() or self._stopping:  # a stopped clock ticks no more
            return
        loop = asyncio.get_running_loop()
        while self._acked(self._tick_out):
            phase = self._tick_out.phase
            now = loop.time()
            took = time.perf_counter() - self._phase_start
            self.phase_seconds[phase] = self.phase_seconds.get(phase, 0.0) + took
            if self.on_phase is not None:
                self.on_phase(phase, took)
            self._acks.pop((self.step, phase), None)
            self._pi += 1
            if self._pi == len(self._order):
                self._pi = 0
                self.step += 1
                if self.step >= self._steps or self._stopping:
                    done.set_result(None)
                    return
            self._begin_phase(now)

    @staticmethod
    async def _wait(cond, event: asyncio.Event, timeout: float) -> bool:
        return await waiting.until(cond, timeout, event)  # cancellation-safe (see minibus.bus.waiting)
