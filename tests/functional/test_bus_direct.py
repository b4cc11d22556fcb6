"""Direct puts: a publication made on the loop's thread when that can neither block nor
overtake an earlier one, through the sender thread otherwise (minibus.bus, "Publishing")."""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys
import threading

from minibus.bus import DIRECT_MAX, PUT_OVERHEAD, Bus, BusSettings, Sender, open_session
from minibus.schemas import Expression, Stimulus, Vocabulary
from minibus.testing import TEST_ZENOH, Recorder, free_port

VOCAB = Vocabulary(stimuli=frozenset({"broccoli"}))

ROUTER = """
import sys, time
from minibus.bus import BusSettings, open_session
s = open_session(BusSettings(endpoint=sys.argv[1], zenoh={"scouting/delay": 0}), "router")
print("up", flush=True)
time.sleep(120)
"""


async def test_an_idle_bus_puts_on_the_loops_thread_and_never_starts_the_sender_thread(router):
    ping, pong = await router.bus(vocabulary=VOCAB), await router.bus(vocabulary=VOCAB)
    got: list[int] = []
    arrived = asyncio.Event()
    pong.subscribe(f"{pong.keys.prefix}/ping", Stimulus, lambda m: pong.publish(f"{pong.keys.prefix}/pong", m))
    ping.subscribe(f"{ping.keys.prefix}/pong", Stimulus, lambda m: (got.append(m.step), arrived.set()))
    rec = await Recorder(ping, f"{ping.keys.prefix}/pong", Stimulus).start()
    rounds = 400  # ~70 kB each way: over the budget, so probes must have been answered on the way
    for step in range(rounds):
        arrived.clear()
        ping.publish(f"{ping.keys.prefix}/ping", Stimulus(name="broccoli", present=True, step=step))
        await asyncio.wait_for(arrived.wait(), 5.0)
    await rec.wait_for(rounds, timeout=5.0)
    assert got == list(range(rounds))
    for bus in (ping, pong):
        sender = bus._sender
        assert (sender.direct, sender.queued) == (rounds, 0)
        assert not sender.started  # no thread, no hand-over: the put was made where publish was called
        assert sender.probes >= 1 and sender.unread < sender.budget  # the router's answers moved the budget on


async def test_a_mixed_sequence_of_direct_and_queued_puts_keeps_its_order(router):
    sender_bus, receiver = await router.bus(vocabulary=VOCAB), await router.bus(vocabulary=VOCAB)
    key = f"{receiver.keys.prefix}/mixed"
    seen: list[int] = []
    receiver.subscribe(key, Expression, lambda m: seen.append(int(m.name.split("_")[1])))
    rec = await Recorder(receiver, key, Expression).start()
    big = "y" * (DIRECT_MAX + 1)  # always through the thread
    blocks, size = 20, 10
    n = blocks * size
    for i in range(n):
        # each block: small puts (direct), a big one (queued), small ones that would be direct
        # if they could overtake it, then a pause: the thread drains, the router answers its probe
        params = {"blob": big} if i % size == 2 else {}
        sender_bus.publish(key, Expression(name=f"e_{i}", source="t", params=params))
        if i % size == size - 1:
            await asyncio.sleep(0.02)
    await rec.wait_for(n, timeout=10.0)
    await asyncio.sleep(0.05)
    assert seen == list(range(n))  # a direct put never overtook a queued one
    sender = sender_bus._sender
    assert sender.queued >= blocks * (size - 2) // 2 and sender.direct >= blocks, (sender.direct, sender.queued)


class _HeldPublisher:
    """A publisher whose first put waits until released (the thread is busy on it)."""

    def __init__(self) -> None:
        self.release = threading.Event()
        self.entered = threading.Event()
        self.sent: list[bytes] = []

    def put(self, payload: bytes) -> None:
        if not self.sent:
            self.entered.set()
            self.release.wait(5.0)
        self.sent.append(payload)


def test_discard_drops_what_waits_in_the_thread_and_a_direct_put_is_never_behind_it(router):
    pub = _HeldPublisher()
    sender = Sender("test", session=router.session())
    try:
        first = b"x" * (DIRECT_MAX + 1)  # through the thread, which then holds it
        assert sender.put(pub, first)
        assert pub.entered.wait(5.0)
        assert sender.put(pub, b"tick-1") and sender.put(pub, b"tick-2")  # queued behind it: not direct
        assert sender.direct == 0 and sender.queued == 3
        assert sender.discard() == 3
        pub.release.set()
        assert sender.flush(5.0)
        assert pub.sent == [first]  # the discarded ticks never went out
        assert sender.put(pub, b"after")  # nothing pending: direct, at once
        assert sender.direct == 1 and pub.sent == [first, b"after"]
    finally:
        pub.release.set()
        sender.close(1.0)


async def test_a_router_stalled_in_a_burst_of_direct_puts_never_freezes_the_loop():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = subprocess.Popen([sys.executable, "-c", ROUTER, endpoint], stdout=subprocess.PIPE, text=True)
    stalled = threading.Event()
    resume = threading.Timer(4.0, lambda: (stalled.clear(), os.kill(router.pid, signal.SIGCONT)))
    session = bus = listener = None
    try:
        assert (await asyncio.to_thread(router.stdout.readline)).strip() == "up"
        session = open_session(BusSettings(mode="client", connect=[endpoint], zenoh=dict(TEST_ZENOH)))
        bus = Bus(session, "mini")
        await bus.start()
        key = bus.keys.expression()
        msg = Expression(name="x", source="test", params={"blob": "y" * 1000})  # small enough to go direct
        cost = len(type(msg).__pydantic_serializer__.to_json(msg)) + len(key) + PUT_OVERHEAD
        beats = []

        async def beat() -> None:
            while True:
                beats.append(stalled.is_set())
                await asyncio.sleep(0.05)

        # a subscriber elsewhere: else Zenoh does not send what no one listens to
        listener = open_session(BusSettings(mode="client", connect=[endpoint], zenoh=dict(TEST_ZENOH)))
        heard = []
        listener.declare_subscriber(key, lambda sample: heard.append(1))
        beater = asyncio.create_task(beat())
        for i in range(200):  # the burst begins with the router reading: direct puts
            bus.publish(key, msg)
            await asyncio.sleep(0.002 if heard else 0.02)
        assert heard  # the route exists: the router forwards what the bus puts
        sender = bus._sender
        assert sender.direct > 0
        os.kill(router.pid, signal.SIGSTOP)
        stalled.set()
        resume.start()  # bounded: the router goes on after 4 s whatever happens here
        direct_at_stop = sender.direct
        big = Expression(name="x", source="test", params={"blob": "y" * 50_000})
        for i in range(4000):  # 2 MB of small ones (over the budget), then 100 MB: far more than
            bus.publish(key, msg if i < 2000 else big)  # the socket buffers and Zenoh's queues hold
            if i % 20 == 0:
                await asyncio.sleep(0)
        direct_after = sender.direct - direct_at_stop
        await asyncio.sleep(0.5)
        beater.cancel()
        during = sum(beats)
        assert during >= 5, f"the loop ran {during} times while the router was stopped"
        # past the budget, nothing more was put on the loop's thread: the rest went to the sender
        assert direct_after * cost <= sender.budget, (direct_after, cost)
        assert sender.queued > 0 and sender.started
        assert bus.stats.dropped > 0  # the router really stalled: the thread's backlog filled up
    finally:
        resume.cancel()
        stalled.clear()
        if router.poll() is None:
            os.kill(router.pid, signal.SIGCONT)
        if bus is not None:
            await bus.close()
        for each in (session, listener):
            if each is not None:
                await asyncio.to_thread(each.close)
        router.kill()
        router.wait(10)
