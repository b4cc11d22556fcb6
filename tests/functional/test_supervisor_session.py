"""The supervisor's clock on the embedded router's own session (one TCP hop less for
every tick and acknowledgement): the lock-stepped run still completes, and the supervisor
still hears its children's health, answers ``minibus list`` and stops its children."""

from __future__ import annotations

import pytest

from minibus.bus import Bus, BusSettings, open_session
from minibus.cli.list import survey_all
from minibus.config.spec import RobotSpec, parse_runtime, vocabulary_of
from minibus.run.supervisor import Supervisor
from minibus.testing import free_port, wait_until


def demo(port: int) -> dict:
    return {
        "robot_id": "suptest",
        "bus": {"mode": "embedded", "endpoint": f"tcp/127.0.0.1:{port}"},
        "supervisor": {"health_period": 0.2, "stop_grace": 3, "watchdog": 0},
        "clock": {"dt": 1.0},
        "services": [
            {"name": "talker", "class": "minibus.testing.demo:Talker", "stepped": True},
            {"name": "listener", "class": "minibus.testing.demo:Listener", "stepped": True},
        ],
    }


@pytest.mark.async_timeout(60)
async def test_clock_on_the_router_session_supervisor_hears_health_serves_list_and_stops_children():
    port = free_port()
    raw = demo(port)
    config, vocabulary = parse_runtime(raw), vocabulary_of(raw)
    seen: dict = {}

    async def started(sup: Supervisor) -> None:
        try:
            seen["on_router"] = sup.router is not None and sup.clock.bus.session is sup.router
            seen["own_bus"] = sup.bus.session is sup.session and sup.session is not sup.router
            # the children's heartbeats reach the supervisor's subscriber on the router session
            await wait_until(lambda: all(c.state == "running" for c in sup.children), 30, "children running")
            # `minibus list` from another session: the supervisor's queryable answers
            bus = Bus(
                open_session(BusSettings(mode="client", connect=[f"tcp/127.0.0.1:{port}"])),
                "suptest",
                vocabulary,
                owns_session=True,
            )
            await bus.start()
            try:

                async def listed() -> bool:
                    rows, sups = await survey_all(bus, 1.0)
                    seen["rows"], seen["sups"] = rows, sups
                    return bool(sups) and {"talker", "listener", "clock"} <= {r["service"] for r in rows}

                await wait_until(listed, 20, "the supervisor and its services listed", seen=lambda: seen, interval=0.2)
            finally:
                await bus.close()
            seen["procs"] = [c.process for c in sup.children]
        finally:
            sup.request_stop()

    sup = Supervisor(RobotSpec.from_mapping(raw).with_runtime(config), period=0.2, on_started=started)
    code = await sup.run()
    assert code == 0, sup.error
    assert seen["on_router"] and seen["own_bus"]
    (status,) = seen["sups"]
    assert {g: s.state for g, s in status.groups.items()} == {"talker": "running", "listener": "running"}
    assert all(r.get("pid") for r in seen["rows"] if r["service"] in ("talker", "listener"))
    assert all(p.exitcode is not None for p in seen["procs"])  # every child stopped
    assert sup.router is not None and sup.router.is_closed()
