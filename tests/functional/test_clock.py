"""The clock: lock-step ordering in simulation, re-sent ticks, and the real-time rate.

Expected lock-step trace for wait_for=[a, b] (acks of one step in either order), checked
on the journal the clock and the services write in this process::

    tick 0, ack a 0, ack b 0, tick 1, ack b 1, ack a 1, tick 2, ...
"""

import asyncio

from structlog.testing import capture_logs

from minibus.bus.schemas import Perception, Tick, TickAck
from minibus.run.clock import Clock
from minibus.service import Phase, QoS, Service, ServiceConfig, Sub
from minibus.testing import ServiceHarness, merged


class StepperParams(ServiceConfig):
    delay: float = 0.0  # seconds each step takes
    lose_ack_of: int | None = None  # the first ack of this step is lost on the way


class Stepper(Service):
    """A stepped test service: records the steps it did, acks each one (maybe late)."""

    Config = StepperParams
    phase = Phase.WORLD

    def __init__(self, ctx):
        super().__init__(ctx)
        self.steps: list[int] = []
        self.lost = False

    async def on_tick(self, tick: Tick) -> None:
        self.steps.append(tick.step)
        if self.config.delay:
            await asyncio.sleep(self.config.delay)  # a slow step, as the test sets it

    def ack(self, step: int) -> None:
        if step == self.config.lose_ack_of and not self.lost:  # sent, and lost on the way
            self.lost = True
            self.acked_step = step
            return
        JOURNAL.append(("ack", self.name, step))
        super().ack(step)


class JournalClock(Clock):
    """The clock, writing each tick it publishes into :data:`JOURNAL`."""

    def publish(self, key, msg):
        if isinstance(msg, Tick):
            JOURNAL.append(("tick", None, msg.step))
        super().publish(key, msg)


# Causal order of what the services and the clock did, all in this process: a service
# writes its ack here before publishing it and the clock writes a tick before publishing
# it, so a tick n+1 written before an ack of n was published before that ack existed.
# (The probe's arrival order is not causal: two Zenoh routes can cross.)
JOURNAL: list[tuple[str, str | None, int]] = []


def sim_clock(h, steps, wait_for, **params):
    JOURNAL.clear()
    return h.service(
        JournalClock, "clock", params={"mode": "sim", "dt": 0.5, "steps": steps, "wait_for": wait_for, **params}
    )


def check_lock_step(trace, services, steps):
    """The probe saw each tick once, in order, and every service's ack of every step;
    the journal shows every tick n+1 published after every service's ack of n."""
    assert [m.step for _, m in trace if isinstance(m, Tick)] == list(range(steps)), trace
    assert sorted((m.step, m.service) for _, m in trace if isinstance(m, TickAck)) == sorted(
        (step, name) for step in range(steps) for name in services
    )
    assert [step for kind, _, step in JOURNAL if kind == "tick"] == list(range(steps))
    acked: dict[int, set[str]] = {}
    for kind, name, step in JOURNAL:
        if kind == "ack":
            acked.setdefault(step, set()).add(name)
        elif step > 0:
            assert acked.get(step - 1) == set(services), f"tick {step} before all acks of {step - 1}: {JOURNAL}"


async def test_sim_clock_waits_for_every_stepped_service(router):
    steps = 8
    async with ServiceHarness(router) as h:
        ticks = await h.record(h.keys.clock_tick(), Tick)
        acks = await h.record(h.keys.clock_ack("*"), TickAck)
        a, b = h.service(Stepper, "a"), h.service(Stepper, "b", params={"delay": 0.005})
        await h.start(a, b)
        clock = sim_clock(h, steps, ["a", "b"])
        await h.start(clock)
        await asyncio.wait_for(clock.finished.wait(), 5.0)
        assert clock.error is None
        await acks.wait_for(2 * steps)
        check_lock_step(merged(ticks, acks), {"a", "b"}, steps)
        assert a.steps == b.steps == list(range(steps))
        assert [(m.t, m.dt, m.mode) for m in ticks.messages][:3] == [
            (0.0, 0.5, "sim"),
            (0.5, 0.5, "sim"),
            (1.0, 0.5, "sim"),
        ]


async def test_a_slow_stepped_service_delays_the_clock(router):
    steps, delay = 5, 0.06
    async with ServiceHarness(router) as h:
        ticks = await h.record(h.keys.clock_tick(), Tick)
        acks = await h.record(h.keys.clock_ack("*"), TickAck)
        await h.start(h.service(Stepper, "fast"), h.service(Stepper, "slow", params={"delay": delay}))
        loop = asyncio.get_running_loop()
        clock = sim_clock(h, steps, ["fast", "slow"])
        start = loop.time()
        await h.start(clock)
        await asyncio.wait_for(clock.finished.wait(), 5.0)
        elapsed = loop.time() - start
        assert elapsed >= steps * delay * 0.9  # one slow step per tick, never overlapped
        await acks.wait_for(2 * steps)
        check_lock_step(merged(ticks, acks), {"fast", "slow"}, steps)
        for step in range(steps - 1):  # the next tick waits for the slow ack, which comes last
            order = [(kind, name) for kind, name, s in JOURNAL if s in (step, step + 1)]
            assert order[:4] == [("tick", None), ("ack", "fast"), ("ack", "slow"), ("tick", None)], order


async def test_a_tick_is_resent_when_an_ack_is_missing(router):
    async with ServiceHarness(router) as h:
        ticks = await h.record(h.keys.clock_tick(), Tick)
        lossy = h.service(Stepper, "lossy", params={"lose_ack_of": 1})
        await h.start(lossy, h.service(Stepper, "steady"))
        clock = sim_clock(h, 3, ["lossy", "steady"], ack_timeout=0.15)
        with capture_logs() as logs:
            await h.start(clock)
            await asyncio.wait_for(clock.finished.wait(), 5.0)
        assert clock.error is None
        await ticks.wait_for(4)
        assert [m.step for m in ticks.messages] == [0, 1, 1, 2]
        resent = [e for e in logs if e["event"] == "tick_resent"]
        assert [(e["step"], e["waiting_for"]) for e in resent] == [(1, ["lossy"])]
        assert lossy.steps == [0, 1, 2]  # the re-sent tick was acknowledged again, not redone


async def test_sim_clock_reports_a_service_that_never_comes_up(router):
    async with ServiceHarness(router) as h:
        clock = sim_clock(h, 3, ["ghost"], startup_timeout=0.2)
        await h.start(clock)
        await asyncio.wait_for(clock.finished.wait(), 2.0)
        assert clock.error == "stepped services never came up: ghost"


async def test_realtime_clock_ticks_at_roughly_its_rate(router):
    dt, window = 0.02, 0.5
    async with ServiceHarness(router) as h:
        ticks = await h.record(h.keys.clock_tick(), Tick)
        await h.start(h.service(Clock, "clock", params={"mode": "realtime", "dt": dt}))
        await asyncio.sleep(window)  # the window the rate is counted in: what is under test
        count = len(ticks)
        assert window / dt * 0.4 <= count <= window / dt * 1.6 + 2, count  # ~25, loosely
        steps = [m.step for m in ticks.messages]
        assert steps == list(range(len(steps)))
        assert all(m.mode == "realtime" and abs(m.t - m.step * dt) < 1e-9 for m in ticks.messages)


async def test_realtime_clock_stops_after_its_steps(router):
    async with ServiceHarness(router) as h:
        ticks = await h.record(h.keys.clock_tick(), Tick)
        clock = h.service(Clock, "clock", params={"mode": "realtime", "dt": 0.01, "steps": 5})
        await h.start(clock)
        await asyncio.wait_for(clock.finished.wait(), 2.0)
        await ticks.wait_for(5)
        await asyncio.sleep(0.05)  # no sixth comes: an absence is waited for with time
        assert [m.step for m in ticks.messages] == [0, 1, 2, 3, 4]


class Deferred(Service):
    """A stepped service whose step ends on a later message (``QoS.STEP``)."""

    phase = Phase.WORLD

    def subscriptions(self):
        return [Sub(self.keys.perception(), Perception, self.on_frame, QoS.STEP)]

    def on_frame(self, msg: Perception) -> None:
        """The step's frame: the step is done."""


async def test_a_resent_tick_is_not_acked_before_the_step_is_done(router):
    async with ServiceHarness(router) as h:
        ticks = await h.record(h.keys.clock_tick(), Tick)
        await h.start(h.service(Deferred, "deferred"))
        clock = sim_clock(h, 1, ["deferred"], ack_timeout=0.05)
        await h.start(clock)
        await ticks.wait_for(3)  # tick 0, re-sent twice while the step is still running
        assert not clock.finished.is_set()
        h.publish(h.keys.perception(), Perception(step=0, t=0.0, present={}))  # the step is done
        await asyncio.wait_for(clock.finished.wait(), 2.0)
        assert {m.step for m in ticks.messages} == {0}


class Faulty(Service):
    """A stepped service whose step raises on odd steps."""

    phase = Phase.WORLD

    def on_tick(self, tick: Tick) -> None:
        if tick.step % 2:
            raise RuntimeError("broken step")


class Silent(Service):
    """A stepped service that never acknowledges (it waits for a message that never comes)."""

    phase = Phase.WORLD

    def subscriptions(self):
        return [Sub(self.keys.perception(), Perception, lambda msg: None, QoS.STEP)]


async def test_a_step_that_raises_is_counted_and_the_run_goes_on(router):
    async with ServiceHarness(router) as h:
        faulty = h.service(Faulty, "faulty")
        await h.start(faulty)
        clock = sim_clock(h, 4, ["faulty"])
        with capture_logs() as logs:
            await h.start(clock)
            await asyncio.wait_for(clock.finished.wait(), 5.0)
        assert clock.error is None and clock.step == 4
        assert faulty.bus.stats.errors == 2
        assert [e["step"] for e in logs if e["event"] == "tick_failed"] == [1, 3]


async def test_a_step_that_never_completes_fails_the_run_after_max_resends(router):
    async with ServiceHarness(router) as h:
        await h.start(h.service(Silent, "silent"))
        clock = sim_clock(h, 3, ["silent"], ack_timeout=0.05, max_resends=3)
        await h.start(clock)
        await asyncio.wait_for(clock.finished.wait(), 5.0)
        assert clock.error == "step 0 never completed: no acknowledgement from silent after 3 resends"


async def test_a_stopped_clock_ticks_no_more(router):
    """Stopping lands at any point of a step (here: many stops at random moments of fast
    real-time steps that wait for a stepped service); the clock never ticks on after it."""
    async with ServiceHarness(router) as h:
        await h.start(h.service(Stepper, "a"))
        ticks = await h.record(h.keys.clock_tick(), Tick)
        loop = asyncio.get_running_loop()
        published = 0  # ticks the clocks asked their bus to publish
        for i in range(15):
            clock = h.service(
                Clock, f"clock{i}", params={"mode": "realtime", "dt": 0.002, "wait_for": ["a"], "ack_timeout": 0.001}
            )
            sent: list[Tick] = []
            publish = clock.publish
            clock.publish = lambda key, msg, publish=publish, sent=sent: (
                sent.append(msg) if isinstance(msg, Tick) else None,
                publish(key, msg),
            )
            await h.start(clock)
            await asyncio.sleep(0.01 + 0.003 * (i % 5))  # a stop at some moment of a step: under test
            start = loop.time()
            await h.stop(clock)
            assert loop.time() - start < 2.0 and clock.finished.is_set()
            at_stop = len(sent)
            await asyncio.sleep(0.03)  # no tick after the stop: an absence is waited for with time
            assert len(sent) == at_stop, f"clock {i} ticked on after stop()"
            published += at_stop
        # and nothing went out but what was published before the stops (a tick put before its
        # clock's stop may still be on its way then; none comes from after it)
        await asyncio.sleep(0.3)  # the ticks in flight arrive; no others: an absence takes time
        assert len(ticks) <= published
