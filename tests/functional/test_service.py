"""Services run with the harness: lifecycle, liveliness, health heartbeat and query."""

import asyncio

from minibus.bus.schemas import Expression, Health, Tick
from minibus.service import Service, Sub
from minibus.testing import ServiceHarness, alive_keys
from minibus.testing.demo import Listener, Talker


class Failing(Service):
    """Raises in its handler for the expression named ``boom``; counts the others."""

    def __init__(self, ctx):
        super().__init__(ctx)
        self.names = []

    def subscriptions(self):
        return [Sub(self.keys.expression(), Expression, self.on_expression)]

    def on_expression(self, msg):
        if msg.name == "boom":
            raise RuntimeError("bug in a handler")
        self.names.append(msg.name)


async def test_listener_publishes_health_with_counters(router):
    async with ServiceHarness(router) as h:
        health = await h.record(h.keys.health("listener"), Health)
        listener = h.service(Listener, "listener", health_period=0.05)
        await h.start(listener)
        for i in range(3):
            h.publish(h.keys.expression(), Expression(name="hello", source="probe", params={"i": i}))
        h.publish_raw(h.keys.expression(), b"garbage")
        await health.wait_until(lambda ms: ms and ms[-1].msgs_in >= 3 and ms[-1].rejected >= 1 and ms[-1].msgs_out >= 1)
        last = health.messages[-1]
        assert (last.service, last.state, last.msgs_in, last.rejected, last.errors) == ("listener", "running", 3, 1, 0)
        assert listener.heard == 3
        uptimes = [m.uptime for m in health.messages]
        assert uptimes == sorted(uptimes)


async def test_health_is_answered_on_query(router):
    async with ServiceHarness(router) as h:
        await h.start(h.service(Listener, "listener", health_period=10), h.service(Talker, "talker", health_period=10))
        replies = await h.probe.query(h.keys.health("*"), Health, timeout=1.0)
        assert sorted(key for key, _ in replies) == ["mini/mini/health/listener", "mini/mini/health/talker"]
        assert {key.rsplit("/", 1)[1]: msg.service for key, msg in replies} == {
            "listener": "listener",
            "talker": "talker",
        }
        assert all(msg.state == "running" and msg.restarts == 0 for _, msg in replies)


async def test_talker_speaks_on_each_tick_and_listener_hears(router):
    async with ServiceHarness(router) as h:
        heard = await h.record(h.keys.expression(), Expression)
        listener = h.service(Listener, "listener")
        await h.start(listener, h.service(Talker, "talker", params={"word": "hola"}))
        for step in range(3):
            h.tick(Tick(step=step, t=float(step), dt=1.0, mode="sim"))
        await heard.wait_for(3)
        assert [(m.name, m.source, m.params["step"]) for m in heard.messages] == [
            ("hola", "talker", 0),
            ("hola", "talker", 1),
            ("hola", "talker", 2),
        ]
        for _ in range(50):
            if listener.heard == 3:
                break
            await asyncio.sleep(0.01)
        assert listener.heard == 3


async def test_a_failing_handler_is_counted_and_the_service_goes_on(router):
    async with ServiceHarness(router) as h:
        health = await h.record(h.keys.health("failing"), Health)
        svc = h.service(Failing, "failing", health_period=0.05)
        await h.start(svc)
        for name in ("one", "boom", "two"):
            h.publish(h.keys.expression(), Expression(name=name, source="probe"))
        await health.wait_until(lambda ms: ms and ms[-1].msgs_in == 3)
        assert health.messages[-1].errors == 1
        assert svc.names == ["one", "two"]


async def test_liveliness_token_follows_the_service(router):
    async with ServiceHarness(router) as h:
        talker = h.service(Talker, "talker")
        await h.start(talker)
        assert "talker" in h.alive
        assert await alive_keys(h.probe, ["mini/mini/alive/talker"]) == ["mini/mini/alive/talker"]
        await h.stop(talker)
        await h.wait_gone("talker")
        assert await alive_keys(h.probe, []) == []
        assert talker.run_state == "stopping"
