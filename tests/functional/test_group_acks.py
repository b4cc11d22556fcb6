"""One acknowledgement per group process and phase (minibus.run.runner.serve_group): the
services of a group on one session send one ``TickAck`` naming them all, after what each
published; the lock-step clock still counts services, and names the one that never
answered."""

from __future__ import annotations

import asyncio

import pytest

from minibus.bus.schemas import Expression, Tick, TickAck
from minibus.run.clock import Clock
from minibus.run.runner import serve_group
from minibus.service import Phase, Pub, Service, ServiceConfig
from minibus.testing import ServiceHarness, merged, wait_until


@pytest.fixture(params=["uvloop", "asyncio"], autouse=True)
def loop_kind(request, monkeypatch):
    """Every test on both event loops: the group's wait differs (uvloop's timers count ms)."""
    monkeypatch.setenv("MINIBUS_LOOP", request.param)
    return request.param


class Params(ServiceConfig):
    mute_at: int | None = None  # never acknowledge this step


class Member(Service):
    """A stepped service that publishes an expression, then acknowledges (unless muted)."""

    Config = Params
    phase = Phase.WORLD

    def publications(self) -> list[Pub]:
        return [Pub(self.keys.expression(), Expression)]

    def on_tick(self, tick: Tick) -> None:
        self.publish(self.keys.expression(), Expression(name=f"{self.name}_{tick.step}", source=self.name))

    def ack(self, step: int) -> None:
        if step != self.config.mute_at:  # a muted step never ends
            super().ack(step)


async def run_group(h: ServiceHarness, services: list[Service], stop: asyncio.Event) -> asyncio.Task:
    session = h.router.session()
    task = asyncio.create_task(serve_group(services, session, stop))
    await wait_until(lambda: {s.name for s in services} <= h.alive, 5.0, "group alive", event=h._alive_changed)
    return task


def clock_of(h: ServiceHarness, steps: int, names: list[str], **params) -> Clock:
    return h.service(Clock, "clock", params={"mode": "sim", "dt": 1.0, "steps": steps, "wait_for": names, **params})


@pytest.mark.async_timeout(20)
async def test_a_group_sends_one_acknowledgement_per_step_after_what_its_services_published(router):
    steps = 6
    async with ServiceHarness(router) as h:
        acks = await h.record(h.keys.clock_ack("*"), TickAck)
        exprs = await h.record(h.keys.expression(), Expression)
        stop = asyncio.Event()
        group = [h.service(Member, n) for n in ("a", "b", "c")]
        task = await run_group(h, group, stop)
        try:
            clock = clock_of(h, steps, ["a", "b", "c"], groups=[["a", "b", "c"]])
            await h.start(clock)
            await asyncio.wait_for(clock.finished.wait(), 10.0)
            assert clock.error is None
            await acks.wait_for(steps)
            await asyncio.sleep(0.1)  # nothing more comes
            got = acks.messages
            # one per step, not one per service (under load a neighbour's tick can come
            # later than the flush waits for: then that step has two)
            assert len(got) < 2 * steps, got
            assert sum(len(m.also) == 2 for m in got) >= steps // 2, got
            per_step: dict[int, list[str]] = {}
            for m in got:
                per_step.setdefault(m.step, []).extend([m.service, *m.also])
            assert {s: sorted(n) for s, n in per_step.items()} == {s: ["a", "b", "c"] for s in range(steps)}
            # each acknowledgement came after the expressions of its step of every service it
            # names (one sender, one order; the probe hears both over the same link); a step
            # split in two (above) has an acknowledgement naming fewer services
            await exprs.wait_for(3 * steps)
            seen: set[str] = set()
            for _key, m in merged(acks, exprs):
                if isinstance(m, Expression):
                    seen.add(m.name)
                else:
                    assert {f"{n}_{m.step}" for n in (m.service, *m.also)} <= seen, (m, seen)
        finally:
            stop.set()
            await asyncio.wait_for(task, 10.0)


@pytest.mark.async_timeout(20)
async def test_one_acknowledgement_per_group_still_names_the_service_that_never_answered(router):
    async with ServiceHarness(router) as h:
        stop = asyncio.Event()
        group = [
            h.service(Member, "steady"),
            h.service(Member, "mute", params={"mute_at": 2}),
            h.service(Member, "other"),
        ]
        task = await run_group(h, group, stop)
        try:
            clock = clock_of(
                h,
                5,
                {0: ["steady", "mute", "other"]},
                ack_timeout=0.1,
                max_resends=2,
                groups=[["steady", "mute", "other"]],
            )
            await h.start(clock)
            await asyncio.wait_for(clock.finished.wait(), 10.0)
            assert clock.error == "step 2 never completed: no acknowledgement from mute after 2 resends"
        finally:
            stop.set()
            await asyncio.wait_for(task, 10.0)


async def test_buses_sharing_a_sender_keep_one_order_and_one_closing_leaves_it_to_the_others(router):
    from minibus.bus import Bus, Sender

    async with ServiceHarness(router) as h:
        exprs = await h.record(h.keys.expression(), Expression)
        session = h.router.session()
        sender = Sender("test")
        a, b = (Bus(session, h.robot_id, h.vocabulary, sender=sender) for _ in range(2))
        await a.start()
        await b.start()
        try:
            for i in range(20):  # alternately from the two buses: one thread, one order
                (a if i % 2 else b).publish(h.keys.expression(), Expression(name=f"e_{i}", source="t"))
            await exprs.wait_for(20)
            assert [m.name for m in exprs.messages] == [f"e_{i}" for i in range(20)]
            await a.close()  # flushes the shared sender, does not end it
            b.publish(h.keys.expression(), Expression(name="after", source="t"))
            await exprs.wait_for(21)
            assert exprs.messages[-1].name == "after"
        finally:
            await b.close()
            sender.close(0.5)
