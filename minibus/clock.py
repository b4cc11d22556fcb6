"""The clock service: drives every clock-driven service in ``dt`` steps.

Real-time mode publishes ``Tick`` every ``dt`` wall seconds (scheduled on the loop's
monotonic clock, so it does not drift). Simulation mode is lock-stepped: it first waits
until every service in ``wait_for`` is alive, then publishes tick ``n`` and waits until
each of them has acknowledged step ``n`` before it publishes ``n + 1``. A tick whose
acknowledgements do not all arrive within ``ack_timeout`` is published again (a
restarted service picks it up; services that already did that step acknowledge again
without redoing it), so a run never hangs on a lost message. Tick ``n`` carries
``t = n * dt`` in both modes.

Subscribes: ``clock/ack/*`` (``TickAck``), ``alive/*`` (liveliness).
Publishes: ``clock/tick`` (``Tick``).
State: the step counter. Failure: a service that never comes up is reported after
``startup_timeout`` and the clock stops (``finished`` is set with ``error``).
"""

from __future__ import annotations

import asyncio
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from minibus.bus import Policy
from minibus.schemas import Tick, TickAck
from minibus.service import Service, Sub


class ClockParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    dt: float = Field(1.0, gt=0, description="simulated seconds per step")
    mode: Literal["realtime", "sim"] = "realtime"
    period: float | None = Field(None, gt=0, description="wall seconds per tick in real time (default dt)")
    steps: int | None = Field(None, ge=1, description="stop after this many steps (sim: required)")
    wait_for: list[str] = Field(default_factory=list, description="stepped services to wait for")
    ack_timeout: float = Field(2.0, gt=0)
    startup_timeout: float = Field(30.0, gt=0)


class Clock(Service):
    """Publishes ticks; in sim mode waits for every stepped service's acknowledgement."""

    Params = ClockParams

    def __init__(self, ctx) -> None:
        super().__init__(ctx)
        self.step = 0
        self.finished = asyncio.Event()
        self.error: str | None = None
        self._acks: dict[int, set[str]] = {}
        self._ack_event = asyncio.Event()
        self._alive: set[str] = set()
        self._alive_event = asyncio.Event()
        self._task: asyncio.Task | None = None

    def subscriptions(self) -> list[Sub]:
        return [Sub(self.keys.clock_ack("*"), TickAck, self.on_ack, Policy.FIFO, maxsize=100_000)]

    async def on_start(self) -> None:
        self.bus.subscribe_liveliness(self.keys.alive("*"), self.on_alive)
        run = self._run_sim if self.params.mode == "sim" else self._run_realtime
        self._task = asyncio.get_running_loop().create_task(self._guard(run()), name="clock")

    async def on_stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            try:
                await self._task
            except asyncio.CancelledError:
                pass

    def on_ack(self, ack: TickAck) -> None:
        if ack.step >= self.step:
            self._acks.setdefault(ack.step, set()).add(ack.service)
            self._ack_event.set()

    def on_alive(self, key: str, alive: bool) -> None:
        name = self.keys.service_of(key, "alive")
        (self._alive.add if alive else self._alive.discard)(name)
        self._alive_event.set()

    def tick(self) -> Tick:
        return Tick(step=self.step, t=self.step * self.params.dt, dt=self.params.dt, mode=self.params.mode)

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
        start = loop.time()
        while self.params.steps is None or self.step < self.params.steps:
            self.publish(self.keys.clock_tick(), self.tick())
            self.step += 1
            await asyncio.sleep(max(0.0, start + self.step * period - loop.time()))

    async def _run_sim(self) -> None:
        expected = set(self.params.wait_for)
        if not await self._wait(lambda: expected <= self._alive, self._alive_event, self.params.startup_timeout):
            missing = sorted(expected - self._alive)
            self.error = f"stepped services never came up: {', '.join(missing)}"
            self.log.error("clock_startup_timeout", missing=missing)
            return
        steps = self.params.steps or 1
        while self.step < steps:
            tick = self.tick()
            while True:
                self.publish(self.keys.clock_tick(), tick)
                done = lambda: expected <= self._acks.get(tick.step, set())  # noqa: E731
                if await self._wait(done, self._ack_event, self.params.ack_timeout):
                    break
                waiting = sorted(expected - self._acks.get(tick.step, set()))
                self.log.warning("tick_resent", step=tick.step, waiting_for=waiting)
            self._acks.pop(tick.step, None)
            self.step += 1

    @staticmethod
    async def _wait(cond, event: asyncio.Event, timeout: float) -> bool:
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout
        while not cond():
            remaining = deadline - loop.time()
            if remaining <= 0:
                return False
            event.clear()
            try:
                await asyncio.wait_for(event.wait(), remaining)
            except asyncio.TimeoutError:
                return cond()
        return True
