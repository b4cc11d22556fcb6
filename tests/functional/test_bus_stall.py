"""A stalled router must not freeze the services publishing to it."""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys
import threading

import pytest

from minibus.bus import Bus, BusSettings, open_session
from minibus.bus.schemas import Expression
from minibus.testing import TEST_ZENOH, free_port

ROUTER = """
import sys, time
from minibus.bus import BusSettings, open_session
s = open_session(BusSettings(endpoint=sys.argv[1], zenoh={"scouting/delay": 0}), "router")
print("up", flush=True)
time.sleep(120)  # alive until the test kills it
"""


STALL_BOUND = 45.0  #: s the router stays stopped at most (resumed as soon as the test has seen the loop run)


@pytest.mark.async_timeout(STALL_BOUND + 30)
async def test_publishing_to_a_stopped_router_does_not_block_the_loop():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = subprocess.Popen([sys.executable, "-c", ROUTER, endpoint], stdout=subprocess.PIPE, text=True)
    stalled = threading.Event()
    resumed = threading.Lock()

    def resume_now() -> None:  # once: from the timer, or when the test has seen the loop run
        if resumed.acquire(blocking=False):
            stalled.clear()
            os.kill(router.pid, signal.SIGCONT)

    resume = threading.Timer(STALL_BOUND, resume_now)
    session = bus = None
    try:
        assert (await asyncio.to_thread(router.stdout.readline)).strip() == "up"
        session = open_session(BusSettings(mode="client", connect=[endpoint], zenoh=dict(TEST_ZENOH)))
        bus = Bus(session, "mini")
        await bus.start()
        big = Expression(name="x", source="test", params={"blob": "y" * 50_000})
        os.kill(router.pid, signal.SIGSTOP)
        stalled.set()
        resume.start()  # bounded: the router goes on after STALL_BOUND s whatever happens here
        beats = []

        async def beat() -> None:
            while True:
                beats.append(stalled.is_set())
                await asyncio.sleep(0.05)  # the loop's heartbeat: what the test counts

        beater = asyncio.create_task(beat())
        for i in range(2000):  # 100 MB: far more than the socket buffers and Zenoh's queues hold
            bus.publish(bus.keys.expression(), big)
            if i % 20 == 0:
                await asyncio.sleep(0)  # a turn for the heartbeat
        await asyncio.sleep(0.5)  # the router still stopped: the loop's beats meanwhile are under test
        resume.cancel()  # the router goes on now, not after a fixed time a loaded machine may
        resume_now()  # need all of for the burst (a loop frozen in a put is resumed by the timer)
        beater.cancel()
        during = sum(beats)
        assert during >= 5, f"the loop ran {during} times while the router was stopped"
        assert bus.stats.dropped > 0  # what could not wait was dropped and counted
    finally:
        resume.cancel()
        stalled.clear()
        if router.poll() is None:
            os.kill(router.pid, signal.SIGCONT)
        if bus is not None:
            await bus.close()
        if session is not None:
            await asyncio.to_thread(session.close)
        router.kill()
        router.wait(10)
