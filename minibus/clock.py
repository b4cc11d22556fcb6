"""The clock service: drives every clock-driven service in ``dt`` steps.

A step is ticked phase by phase: ``wait_for`` maps each phase to the stepped services
that work in it (a plain list means phase 0), and the clock publishes ``Tick(step=n,
phase=p)`` for each phase in order, waiting for the acknowledgements of that phase's
services before the next phase. Because each service acknowledges after it has
published, and Zenoh delivers in order along the way, every phase sees what the earlier
phases of the step published: a stimulus perceived in step ``n`` is decided on in step
``n``, the same way in both modes.

Simulation mode is lock-stepped: it first waits until every service in ``wait_for`` is
alive, then steps as fast as the acknowledgements come. A tick whose acknowledgements do
not all arrive within ``ack_timeout`` is published again (a restarted service picks it
up; services that already did that step acknowledge again without redoing it), so a run
never hangs on a lost message; after ``max_resends`` the run fails with an error naming
the services that never answered. Real-time mode waits up to ``startup_timeout`` for the
stepped services too (then starts without the missing ones), then starts a step every
``period`` wall seconds
(on the loop's monotonic clock, so it does not drift) and waits for each phase at most
``ack_timeout`` (and never past the step's period), then moves on: a dead service does
not stop the robot. Tick ``n`` carries ``t = n * dt`` in both modes.

Subscribes: ``clock/ack/*`` (``TickAck``), ``alive/*`` (liveliness).
Publishes: ``clock/tick/<phase>`` (``Tick``): a service hears only its own phase.
State: the step counter. Failure: a service that never comes up is reported after
``startup_timeout`` and the clock stops (``finished`` is set with ``error``).
"""

from __future__ import annotations

import asyncio
from typing import Callable, Literal

from pydantic import BaseModel, ConfigDict, Field

from minibus import waiting
from minibus.bus import Policy
from minibus.schemas import Tick, TickAck
from minibus.service import Service, Sub


class ClockParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    dt: float = Field(1.0, gt=0, description="simulated seconds per step")
    mode: Literal["realtime", "sim"] = "realtime"
    period: float | None = Field(None, gt=0, description="wall seconds per tick in real time (default dt)")
    steps: int | None = Field(None, ge=1, description="stop after this many steps (sim: required)")
    wait_for: list[str] | dict[int, list[str]] = Field(
        default_factory=list, description="stepped services to wait for, per phase")
    ack_timeout: float = Field(2.0, gt=0)
    max_resends: int = Field(30, ge=1, description="sim: resends of one tick before the run fails")
    startup_timeout: float = Field(30.0, gt=0)


class Clock(Service):
    """Publishes ticks; in sim mode waits for every stepped service's acknowledgement."""

    Params = ClockParams

    def __init__(self, ctx) -> None:
        super().__init__(ctx)
        self.step = 0
        self.finished = asyncio.Event()
        self.error: str | None = None
        self._acks: dict[tuple[int, int], set[str]] = {}
        wait = self.params.wait_for
        self.phases: dict[int, set[str]] = (
            {int(p): set(names) for p, names in wait.items()} if isinstance(wait, dict) else {0: set(wait)})
        self.phases = {p: self.phases[p] for p in sorted(self.phases)} or {0: set()}
        self.expected = set().union(*self.phases.values())
        self._ack_event = asyncio.Event()
        self._alive: set[str] = set()
        self._alive_event = asyncio.Event()
        self._task: asyncio.Task | None = None
        self._stopping = False
        self.elapsed: float | None = None  # wall seconds the lock-stepped steps took
        self.phase_seconds: dict[int, float] = {}  # of which, per phase
        self.on_phase: Callable[[int, float], None] | None = None  # (phase, wall seconds) per phase of a step

    def publications(self) -> list[str]:
        return [self.keys.clock_tick("*")]

    def subscriptions(self) -> list[Sub]:
        return [Sub(self.keys.clock_ack("*"), TickAck, self.on_ack, Policy.FIFO, maxsize=100_000)]

    async def on_start(self) -> None:
        self.bus.subscribe_liveliness(self.keys.alive("*"), self.on_alive)
        run = self._run_sim if self.params.mode == "sim" else self._run_realtime
        self._task = asyncio.get_running_loop().create_task(self._guard(run()), name="clock")

    async def on_stop(self) -> None:
        self._stopping = True  # the loops check it too: a stop never depends on one cancellation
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
        self._alive_event.set()

    def current_step(self) -> int | None:
        return self.step

    def on_ack(self, ack: TickAck) -> None:
        # only the step being ticked can be acknowledged (an ack of a later step is a lie,
        # and keeping it would grow without bound), and only by a service it waits for
        if ack.step == self.step and ack.service in self.phases.get(ack.phase, ()):
            self._acks.setdefault((ack.step, ack.phase), set()).add(ack.service)
            self._ack_event.set()

    def on_alive(self, key: str, alive: bool) -> None:
        name = self.keys.service_of(key, "alive")
        (self._alive.add if alive else self._alive.discard)(name)
        self._alive_event.set()

    def tick(self, phase: int = 0) -> Tick:
        return Tick(step=self.step, phase=phase, t=self.step * self.params.dt, dt=self.params.dt,
                    mode=self.params.mode)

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
        period = self.params.period or self.params.dt
        expected = self.expected
        if not await self._wait(lambda: expected <= self._alive, self._alive_event, self.params.startup_timeout):
            self.log.warning("clock_starting_without", missing=sorted(expected - self._alive))
        start = loop.time()
        while not self._stopping and (self.params.steps is None or self.step < self.params.steps):
            step_end = start + (self.step + 1) * period
            for phase, names in self.phases.items():
                tick = self.tick(phase)
                phase_start = loop.time()
                self.publish(self.keys.clock_tick(tick.phase), tick)
                if names:
                    budget = min(self.params.ack_timeout, max(0.0, step_end - loop.time()))
                    if not await self._wait(lambda: self._acked(tick), self._ack_event, budget):
                        missing = sorted(names - self._acks.get((tick.step, phase), set()))
                        self.log.warning("phase_not_acked", step=tick.step, phase=phase, missing=missing)
                if self.on_phase is not None:
                    self.on_phase(phase, loop.time() - phase_start)
                self._acks.pop((tick.step, phase), None)
            self.step += 1
            await asyncio.sleep(max(0.0, step_end - loop.time()))

    async def _run_sim(self) -> None:
        expected = self.expected
        if not await self._wait(lambda: expected <= self._alive, self._alive_event, self.params.startup_timeout):
            missing = sorted(expected - self._alive)
            self.error = f"stepped services never came up: {', '.join(missing)}"
            self.log.error("clock_startup_timeout", missing=missing)
            return
        steps = self.params.steps or 1
        loop = asyncio.get_running_loop()
        started = loop.time()
        while self.step < steps and not self._stopping:
            for phase, names in self.phases.items():
                tick = self.tick(phase)
                phase_start = loop.time()
                for attempt in range(self.params.max_resends + 1):
                    self.publish(self.keys.clock_tick(tick.phase), tick)
                    if await self._wait(lambda: self._acked(tick), self._ack_event, self.params.ack_timeout):
                        break
                    waiting = sorted(names - self._acks.get((tick.step, phase), set()))
                    self.log.warning("tick_resent", step=tick.step, phase=phase, waiting_for=waiting)
                else:
                    self.error = (f"step {tick.step} never completed: no acknowledgement from "
                                  f"{', '.join(waiting)} after {self.params.max_resends} resends")
                    return
                self.phase_seconds[phase] = self.phase_seconds.get(phase, 0.0) + loop.time() - phase_start
                if self.on_phase is not None:
                    self.on_phase(phase, loop.time() - phase_start)
                self._acks.pop((tick.step, phase), None)
            self.step += 1
        self.elapsed = loop.time() - started
        self.log.info("clock_finished", steps=self.step, seconds=round(self.elapsed, 3),
                      phases={p: round(x, 3) for p, x in self.phase_seconds.items()})

    @staticmethod
    async def _wait(cond, event: asyncio.Event, timeout: float) -> bool:
        return await waiting.until(cond, timeout, event)  # cancellation-safe (see minibus.waiting)
