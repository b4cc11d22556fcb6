"""GroupAcks' wait for a member whose tick is still coming (minibus.run.runner): the member's
own acknowledgement ends the wait at once, on either event loop, and a member that never
comes holds the others back only for the bounded wait."""

from __future__ import annotations

import asyncio

import pytest

from minibus.bus import waiting
from minibus.run.runner import GroupAcks


class FakeBus:
    def pending(self) -> int:
        return 0


class Member:
    """What GroupAcks reads of a service."""

    def __init__(self, name: str, sent: list) -> None:
        self.name, self.phase, self.stepped, self.run_state = name, 0, True, "running"
        self.on_tick = lambda tick: None
        self.bus = FakeBus()
        self.acked_step = self.last_step = -1
        self._sent = sent

    def tick(self, step: int) -> None:
        self.last_step = step

    def ack(self, acks: GroupAcks, step: int) -> None:
        self.acked_step = step
        acks.add(self, step)

    def publish_ack(self, step: int, also: tuple) -> None:
        self._sent.append((self.name, step, also))


@pytest.fixture(params=["uvloop", "asyncio"])
def loop_kind(request, monkeypatch):
    monkeypatch.setenv("MINIBUS_LOOP", request.param)  # the async test runs on this loop
    return request.param


async def test_the_late_members_ack_ends_the_wait_at_once(loop_kind, monkeypatch):
    monkeypatch.setattr(GroupAcks, "DEFER", 5.0)  # a wait that would outlast the test
    monkeypatch.setattr(GroupAcks, "UV_DEFER", 5.0)
    sent: list = []
    a, b = Member("a", sent), Member("b", sent)
    acks = GroupAcks([a, b])
    a.tick(1)
    a.ack(acks, 1)  # b has not had its tick yet: the flush waits for it
    await asyncio.sleep(0.01)  # and sends nothing meanwhile: an absence is waited for with time
    assert sent == [] and acks._timer is not None
    b.tick(1)
    b.ack(acks, 1)
    await waiting.until(lambda: sent, 1.0)  # not 5 s
    assert sent == [("a", 1, ("b",))]
    assert acks._timer is None


async def test_a_member_that_never_comes_holds_the_others_only_so_long(loop_kind):
    sent: list = []
    a, b = Member("a", sent), Member("b", sent)
    acks = GroupAcks([a, b])
    a.tick(1)
    a.ack(acks, 1)
    loop = asyncio.get_running_loop()
    t0 = loop.time()
    await waiting.until(lambda: sent, 2.0, interval=0.001)
    assert sent == [("a", 1, ())]  # sent without b, after the bounded wait
    assert loop.time() - t0 < 0.5
