"""The harness itself: bounded waits with clear failures, and a clean shutdown."""

import asyncio

import pytest

from minibus.bus.schemas import Expression, Health
from minibus.service import Service
from minibus.testing import Router, ServiceHarness, free_port, merged


class BrokenStart(Service):
    async def on_start(self):
        raise RuntimeError("device missing")


class NeverStops(Service):
    async def on_stop(self):
        await asyncio.sleep(30)  # a stop that hangs: what the harness must bound


def test_free_port_is_bindable():
    import socket

    port = free_port()
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", port))


def test_each_router_has_its_own_port_and_closes_its_sessions():
    with Router() as a, Router() as b:
        assert a.port != b.port
        assert a.endpoint == f"tcp/127.0.0.1:{a.port}"
        settings = a.client_settings()
        assert settings.mode == "client" and settings.connect == [a.endpoint]
        assert not settings.multicast_scouting
        sessions = [a.session(), a.session()]
    assert all(s.is_closed() for s in sessions)


async def test_wait_for_fails_clearly_and_does_not_hang(router):
    async with ServiceHarness(router) as h:
        rec = await h.record(h.keys.expression(), Expression)
        h.publish(h.keys.expression(), Expression(name="only", source="probe"))
        await rec.wait_for(1)
        loop = asyncio.get_running_loop()
        start = loop.time()
        with pytest.raises(
            AssertionError,
            match=r"mini/mini/expression: expected at least 2 message\(s\) "
            r"within 0.2s; got 1 message\(s\), last: .*'only'",
        ):
            await rec.wait_for(2, timeout=0.2)
        assert loop.time() - start < 1.0
        with pytest.raises(AssertionError, match="expected a bad name"):
            await rec.wait_until(lambda ms: any(m.name == "x" for m in ms), 0.1, what="a bad name")


async def test_merged_keeps_the_probe_arrival_order(router):
    async with ServiceHarness(router) as h:
        a = await h.record(h.keys.expression(), Expression)
        b = await h.record(h.keys.health("*"), Health)
        h.publish(h.keys.expression(), Expression(name="first", source="p"))
        await a.wait_for(1)
        h.publish(h.keys.health("x"), Health(service="x", pid=1, host="h", started_at=0, uptime=0))
        await b.wait_for(1)
        h.publish(h.keys.expression(), Expression(name="third", source="p"))
        await a.wait_for(2)
        assert [type(m).__name__ for _, m in merged(a, b)] == ["Expression", "Health", "Expression"]


async def test_a_service_that_fails_to_start_is_reported_and_released(router):
    async with ServiceHarness(router) as h:
        broken = h.service(BrokenStart, "broken")
        with pytest.raises(AssertionError, match="'broken' exited while starting: RuntimeError"):
            await h.start(broken, timeout=2.0)
        mailboxes = [t for t in asyncio.all_tasks() if t.get_name() == "bus-mailbox"]
        assert mailboxes == [h.probe._task]  # the broken service's bus was closed by serve()
        assert broken.bus._subs == set()


async def test_a_service_that_does_not_stop_is_reported_not_hung(router):
    h = ServiceHarness(router, stop_timeout=0.2)
    with pytest.raises(AssertionError, match="'stuck' did not stop within 0.2s"):
        async with h:
            await h.start(h.service(NeverStops, "stuck"))
    assert h.probe is None


async def test_a_private_router_is_closed_on_exit():
    async with ServiceHarness() as h:
        await h.start(h.service(Service, "plain"))
        router = h.router
        assert router.port is not None
    assert router._router is None and router._sessions == []
