"""Whom the lock-step clock believes: an acknowledgement counts only on the acknowledging
service's own key, and ``TickAck.also`` names only services of the sender's group process
(``ClockParams.groups``, given by the supervisor; none on a secured robot)."""

from __future__ import annotations

import asyncio
from types import SimpleNamespace

import pytest

from minibus.bus.schemas import TickAck
from minibus.run.clock import Clock
from minibus.run.runner import GroupAcks
from minibus.testing import ServiceHarness
from tests.functional.test_group_acks import Member, run_group


def clock(h: ServiceHarness, **params) -> Clock:
    return h.service(Clock, "clock", params={"mode": "sim", "dt": 1.0, "steps": 3, **params})


async def test_an_acknowledgement_on_another_services_key_is_not_counted(router):
    async with ServiceHarness(router) as h:
        c = clock(h, wait_for=["a", "b"])
        c.on_ack(TickAck(service="a", step=0, phase=0), h.keys.clock_ack("intruder"))
        c.on_ack(TickAck(service="b", step=0, phase=0), h.keys.clock_ack("a"))
        assert c._acks.get((0, 0), set()) == set() and c.refused_acks == 2
        c.on_ack(TickAck(service="a", step=0, phase=0), h.keys.clock_ack("a"))
        assert c._acks[(0, 0)] == {"a"} and c.refused_acks == 2


async def test_also_names_only_the_senders_own_group(router):
    async with ServiceHarness(router) as h:
        c = clock(h, wait_for=["a", "b", "c", "d"], groups=[["a", "b"], ["c", "d"]])
        c.on_ack(TickAck(service="a", step=0, phase=0, also=("b", "c", "d")), h.keys.clock_ack("a"))
        assert c._acks[(0, 0)] == {"a", "b"} and c.refused_acks == 1  # c and d are another process's
        c.on_ack(TickAck(service="c", step=0, phase=0, also=("d",)), h.keys.clock_ack("c"))
        assert c._acks[(0, 0)] == {"a", "b", "c", "d"} and c.refused_acks == 1
        lone = clock(h, wait_for=["a", "b"])  # no groups (a secured robot, or in one process): no also
        lone.on_ack(TickAck(service="a", step=0, phase=0, also=("b",)), h.keys.clock_ack("a"))
        assert lone._acks[(0, 0)] == {"a"} and lone.refused_acks == 1


@pytest.mark.async_timeout(20)
async def test_a_forged_acknowledgement_over_the_bus_does_not_complete_a_step(router):
    """A client on the bus acknowledges for a service that never answers, on the client's
    own key, and with ``also`` as a service outside that service's group: the step still
    fails, naming it. (Acknowledging on the victim's own key is not refused: without
    ``bus.security`` anyone may publish there; the router's ACL is what closes it.)"""
    async with ServiceHarness(router) as h:
        stop = asyncio.Event()
        group = [h.service(Member, "steady"), h.service(Member, "mute", params={"mute_at": 1})]
        task = await run_group(h, group, stop)
        try:
            c = clock(h, wait_for=["steady", "mute"], groups=[["steady", "mute"]], ack_timeout=0.2, max_resends=3)
            forger = await router.bus()

            def forge(tick) -> None:  # every tick, at once
                forger.publish(h.keys.clock_ack("intruder"), TickAck(service="mute", step=tick.step, phase=0))
                forger.publish(
                    h.keys.clock_ack("intruder"), TickAck(service="intruder", step=tick.step, phase=0, also=("mute",))
                )

            from minibus.bus.schemas import Tick

            forger.subscribe(h.keys.clock_tick("*"), Tick, forge)
            await h.start(c)
            await asyncio.wait_for(c.finished.wait(), 10.0)
            assert c.error == "step 1 never completed: no acknowledgement from mute after 3 resends"
            assert c.refused_acks >= 2
        finally:
            stop.set()
            await asyncio.wait_for(task, 10.0)


async def test_a_stopping_member_does_not_take_its_groups_acknowledgement_with_it():
    sent: list[tuple[str, int, tuple[str, ...]]] = []

    def member(name: str, state: str = "running"):
        m = SimpleNamespace(name=name, phase=0, bus=object(), run_state=state, stepped=True, on_tick=None)
        m.publish_ack = lambda step, also=(): sent.append((name, step, also))
        return m

    first, second, third = member("first", "stopping"), member("second"), member("third")
    acks = GroupAcks([first, second, third])
    for m in (first, second, third):
        acks.add(m, 4)
    await asyncio.sleep(0.01)  # the flush runs on the next turn of the loop
    assert sent == [("second", 4, ("third",))]
