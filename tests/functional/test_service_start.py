"""Handlers start after ``on_start``: what arrives while it runs waits, bounded and in order.

Scenario (a 0.3 s ``on_start``, five messages published during it)::

    on_start begins ── 5 expressions published ── on_start ends ── 5 handled, in order
"""

import asyncio

from minibus.bus import Policy
from minibus.bus.schemas import Expression, Tick, TickAck
from minibus.service import Phase, QoS, Service, Sub
from minibus.testing import ServiceHarness, sync, wait_until


class SlowStart(Service):
    """Takes 0.3 s to start; records, for each message, whether on_start had returned."""

    phase = Phase.WORLD
    policy = Policy.FIFO
    maxsize: int | None = None
    handler_is_async = False

    def __init__(self, ctx):
        super().__init__(ctx)
        self.entered = asyncio.Event()
        self.started = False
        self.heard: list[tuple[str, bool]] = []
        self.ticks: list[tuple[int, bool]] = []

    def subscriptions(self):
        handler = self.on_expression_async if self.handler_is_async else self.on_expression
        return [Sub(self.keys.expression(), Expression, handler, QoS(self.policy, self.maxsize))]

    async def on_start(self):
        await sync(self.bus)  # the subscriptions have reached the router: nothing published now is lost
        self.entered.set()
        await asyncio.sleep(0.3)
        self.started = True

    def on_expression(self, msg):
        self.heard.append((msg.name, self.started))

    async def on_expression_async(self, msg):
        await asyncio.sleep(0)
        self.heard.append((msg.name, self.started))

    def on_tick(self, tick):
        self.ticks.append((tick.step, self.started))


async def _start_and_publish(h, service, n=5, tick=False):
    starting = asyncio.get_running_loop().create_task(h.start(service))
    await asyncio.wait_for(service.entered.wait(), 3.0)
    for i in range(n):
        h.publish(h.keys.expression(), Expression(name=f"m{i}", source="probe"))
    if tick:
        h.tick(Tick(step=0, t=0.0, dt=1.0, mode="sim"))
    await starting


async def _wait(cond, what, timeout=3.0):
    await wait_until(cond, timeout, what)


async def test_messages_during_on_start_are_handled_after_it_in_order(router):
    async with ServiceHarness(router) as h:
        acks = await h.record(h.keys.clock_ack("slow"), TickAck)
        service = h.service(SlowStart, "slow")
        await _start_and_publish(h, service, tick=True)
        await _wait(lambda: len(service.heard) == 5 and service.ticks, "5 messages and a tick handled")
        # seen before: 5 of 5 handled during on_start (every flag False)
        assert service.heard == [(f"m{i}", True) for i in range(5)]
        assert service.ticks == [(0, True)]
        ((_, ack),) = await acks.wait_for(1)  # the held tick is acknowledged once on_start is over
        assert ack.step == 0
        # after start, handlers are called as usual
        h.publish(h.keys.expression(), Expression(name="later", source="probe"))
        await _wait(lambda: len(service.heard) == 6, "the 6th message")
        assert service.heard[-1] == ("later", True)


async def test_async_handlers_wait_for_on_start_too(router):
    async with ServiceHarness(router) as h:
        service = h.service(SlowStart, "slow")
        service.handler_is_async = True
        await _start_and_publish(h, service)
        await _wait(lambda: len(service.heard) == 5, "5 messages handled")
        assert service.heard == [(f"m{i}", True) for i in range(5)]


async def test_what_waits_for_on_start_is_bounded_by_the_subscription_policy(router):
    async with ServiceHarness(router) as h:
        fifo = h.service(SlowStart, "fifo")
        fifo.maxsize = 3
        await _start_and_publish(h, fifo)
        await _wait(lambda: len(fifo.heard) == 3, "the 3 held messages handled")
        await asyncio.sleep(0.1)  # nothing else comes
        assert fifo.heard == [("m0", True), ("m1", True), ("m2", True)]  # FIFO: the first maxsize, newer dropped
        assert fifo.bus.stats.dropped == 2
        await h.stop(fifo)

        latest = h.service(SlowStart, "latest")
        latest.policy = Policy.LATEST
        await _start_and_publish(h, latest)
        await _wait(lambda: latest.heard, "the held message handled")
        await asyncio.sleep(0.1)
        assert latest.heard == [("m4", True)]  # LATEST: only the newest
