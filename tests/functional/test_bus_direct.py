"""Direct puts: a publication made on the loop's thread when that can neither block nor
overtake an earlier one, through the sender thread otherwise (minibus.bus, "Publishing")."""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from minibus.bus import Bus, BusSettings, Sender, open_session
from minibus.bus.schemas import Expression, Stimulus, Vocabulary
from minibus.bus.sender import DIRECT_MAX, PUT_OVERHEAD
from minibus.testing import TEST_ZENOH, Recorder, free_port, wait_until
from tests.functional.test_bus_stall import ROUTER  # a router in a process of its own, to SIGSTOP

VOCAB = Vocabulary(stimuli=frozenset({"broccoli"}))
#: s a stopped router or subscriber stays stopped at most: far more than a loaded machine
#: takes for the burst (the tests resume it as soon as the burst is over)
STALL_BOUND = 45.0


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
        if i % size == size - 1:  # the thread has drained and the router answered its probe
            sender = sender_bus._sender
            await wait_until(
                lambda: not sender.pending and sender._probe is None,
                10.0,
                "the sender's thread drained and its probe answered",
            )
    await rec.wait_for(n, timeout=10.0)
    await wait_until(lambda: len(seen) >= n, 5.0, "every message in the handler", seen=lambda: len(seen))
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


@pytest.mark.async_timeout(STALL_BOUND + 30)
async def test_a_router_stalled_in_a_burst_of_direct_puts_never_freezes_the_loop():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = subprocess.Popen([sys.executable, "-c", ROUTER, endpoint], stdout=subprocess.PIPE, text=True)
    stalled = threading.Event()
    resumed = threading.Lock()

    def resume_now() -> None:  # once: from the timer, or when the test has seen the loop run
        if resumed.acquire(blocking=False):
            stalled.clear()
            os.kill(router.pid, signal.SIGCONT)

    resume = threading.Timer(STALL_BOUND, resume_now)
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
                await asyncio.sleep(0.05)  # the loop's heartbeat: what the test counts

        # a subscriber elsewhere: else Zenoh does not send what no one listens to
        listener = open_session(BusSettings(mode="client", connect=[endpoint], zenoh=dict(TEST_ZENOH)))
        heard = []
        listener.declare_subscriber(key, lambda sample: heard.append(1))
        beater = asyncio.create_task(beat())

        def put_until_heard() -> bool:
            if not heard:
                bus.publish(key, msg)
            return bool(heard)

        await wait_until(put_until_heard, 10.0, "the route to the listener", interval=0.02)
        for _ in range(200):  # the burst begins with the router reading: direct puts
            bus.publish(key, msg)
            await asyncio.sleep(0.002)  # paced: each put finds the budget and goes direct
        assert heard  # the route exists: the router forwards what the bus puts
        sender = bus._sender
        assert sender.direct > 0
        os.kill(router.pid, signal.SIGSTOP)
        stalled.set()
        resume.start()  # bounded: the router goes on after STALL_BOUND s whatever happens here
        direct_at_stop = sender.direct
        big = Expression(name="x", source="test", params={"blob": "y" * 50_000})
        for i in range(4000):  # 2 MB of small ones (over the budget), then 100 MB: far more than
            bus.publish(key, msg if i < 2000 else big)  # the socket buffers and Zenoh's queues hold
            if i % 20 == 0:
                await asyncio.sleep(0)  # a turn for the heartbeat
        direct_after = sender.direct - direct_at_stop
        await asyncio.sleep(0.5)  # the router still stopped: the loop's beats meanwhile are under test
        resume.cancel()  # the router goes on now, not after a fixed time a loaded machine may
        resume_now()  # need all of for the burst (a loop frozen in a put is resumed by the timer)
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


#: Zenoh closes a link whose ``BLOCK`` put has waited ``wait_before_close`` (5 s by default):
#: the router its egress to the stopped subscriber, our session its link to the router. On a
#: loaded machine the burst can take longer than that to fill our link and the sender's
#: backlog, and a closed link ends the stall the test is about: keep them open past STALL_BOUND.
KEEP_BLOCKED_LINKS = {
    "transport/link/tx/queue/congestion_control/block/wait_before_close": int(2 * STALL_BOUND * 1e6)
}  # us
PATIENT_ROUTER = f"""
import sys, time
from minibus.bus import BusSettings, open_session
s = open_session(BusSettings(endpoint=sys.argv[1], router_zenoh={KEEP_BLOCKED_LINKS!r}), "router")
print("up", flush=True)
time.sleep(120)  # alive until the test kills it
"""

SLOW_SUBSCRIBER = """
import sys, time
from minibus.bus import BusSettings, open_session
s = open_session(BusSettings(mode="client", connect=[sys.argv[1]], zenoh={"scouting/delay": 0}))
seen = []
def on_sample(sample):
    if not seen:
        print("got", flush=True)
    seen.append(1)
s.declare_subscriber(sys.argv[2], on_sample)
print("up", flush=True)
time.sleep(120)  # alive until the test kills it
"""


@pytest.mark.async_timeout(STALL_BOUND + 30)
async def test_samples_from_others_are_no_proof_the_router_reads_our_link():
    """A router whose reader of our link is blocked on a full egress (a stopped subscriber
    of our key) still forwards another session's samples to us: the loop must not take
    them for a proof that its direct puts are read, and stays live."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = subprocess.Popen([sys.executable, "-c", PATIENT_ROUTER, endpoint], stdout=subprocess.PIPE, text=True)
    slow = None
    stalled = threading.Event()
    session = bus = chatter = None
    chatting = threading.Event()
    window: list[float] = []  # when the subscriber was stopped, and resumed
    resumed = threading.Lock()

    def resume_now() -> None:  # once: from the timer, or when the burst is over
        if resumed.acquire(blocking=False):
            window.append(time.monotonic())
            stalled.clear()
            os.kill(slow.pid, signal.SIGCONT)

    resume = threading.Timer(STALL_BOUND, resume_now)
    try:
        assert (await asyncio.to_thread(router.stdout.readline)).strip() == "up"
        session = open_session(
            BusSettings(mode="client", connect=[endpoint], zenoh={**TEST_ZENOH, **KEEP_BLOCKED_LINKS})
        )
        bus = Bus(session, "mini", VOCAB)
        await bus.start()
        key = bus.keys.expression()
        slow = subprocess.Popen(
            [sys.executable, "-c", SLOW_SUBSCRIBER, endpoint, key], stdout=subprocess.PIPE, text=True
        )
        assert (await asyncio.to_thread(slow.stdout.readline)).strip() == "up"
        # another session publishes to the bus all along: the router forwards it whatever our link does
        chatter = open_session(BusSettings(mode="client", connect=[endpoint], zenoh=dict(TEST_ZENOH)))
        chat_key = f"{bus.keys.prefix}/chat"
        heard: list[bool] = []
        fresh = asyncio.Event()
        bus.subscribe(chat_key, Stimulus, lambda m: (heard.append(stalled.is_set()), fresh.set()))
        chat = Stimulus(name="broccoli", present=True, step=0).model_dump_json()

        def chat_on() -> None:
            while not chatting.wait(0.001):
                chatter.put(chat_key, chat)

        talker = threading.Thread(target=chat_on, daemon=True)
        talker.start()
        msg = Expression(name="x", source="test", params={"blob": "y" * 1000})

        async def until_heard() -> None:
            while True:
                bus.publish(key, msg)
                await asyncio.sleep(0.01)  # the pace of the puts until the subscriber prints "got"

        pinger = asyncio.create_task(until_heard())  # direct puts, until the slow subscriber hears them
        line = await asyncio.wait_for(asyncio.to_thread(slow.stdout.readline), 10.0)
        pinger.cancel()
        assert line.strip() == "got"  # the route exists
        sender = bus._sender
        assert sender.direct > 0
        beats: list[float] = []

        async def beat() -> None:
            while True:
                beats.append(time.monotonic())
                await asyncio.sleep(0.05)  # the loop's heartbeat: what the test counts

        beater = asyncio.create_task(beat())
        os.kill(slow.pid, signal.SIGSTOP)
        window.append(time.monotonic())
        stalled.set()
        resume.start()  # bounded: the subscriber goes on after STALL_BOUND s whatever happens here
        # up to 100 MB, each put small enough to go direct, in chunks within the budget, each
        # chunk after a new sample of the chatter: the slow egress fills, then our link. Only
        # while nothing waits in the sender's thread can the next put be direct (and a sample
        # taken for a proof let it block the loop): once the thread is stuck, nothing to wait for
        near_max = Expression(name="x", source="test", params={"blob": "y" * (DIRECT_MAX - 1000)})
        for i in range(14_000):
            bus.publish(key, near_max)
            if i % 4 == 3 and not sender.pending:
                fresh.clear()
                try:
                    await asyncio.wait_for(fresh.wait(), 0.05)
                except TimeoutError:
                    pass
            elif i % 4 == 3:
                await asyncio.sleep(0)  # a turn for the heartbeat
            if bus.stats.dropped > 100 or not stalled.is_set():
                break
        # the burst is over (dropped, or 100 MB put): resume the subscriber now rather than
        # after a fixed time, which a loaded machine may need all of to fill our link (a loop
        # frozen in a put never gets here: the timer resumes it, and the gap below shows it)
        resume.cancel()
        resume_now()
        beater.cancel()
        start, end = window
        points = [start, *(t for t in beats if start < t < end), end]
        gap = max(b - a for a, b in zip(points, points[1:]))
        # the loop may wait 0.5 s for room in the thread's full backlog, never for the router
        assert len(points) >= 7 and gap < 2.0, (
            f"the loop ran {len(points) - 2} times, once not for {gap:.1f} s, while our link was not read"
        )
        assert sum(heard) > 0  # other samples kept coming meanwhile
        assert bus.stats.dropped > 0  # our link really stopped being read: the thread's backlog filled up
    finally:
        resume.cancel()
        chatting.set()
        stalled.clear()
        if slow is not None:
            if slow.poll() is None:
                os.kill(slow.pid, signal.SIGCONT)
            slow.kill()
            slow.wait(10)
        if bus is not None:
            await bus.close()
        for each in (session, chatter):
            if each is not None:
                await asyncio.to_thread(each.close)
        router.kill()
        router.wait(10)


async def test_buses_on_one_session_share_its_sender_and_each_discards_only_its_own(router):
    """One budget of direct puts per session (one transmit queue), one order across its
    buses; a bus's discard (a stopping clock's) leaves the other buses' puts alone."""
    session = router.session()
    a, b = Bus(session, "mini", VOCAB), Bus(session, "mini", VOCAB)
    await a.start()
    await b.start()
    receiver = await router.bus(vocabulary=VOCAB)
    key = f"{receiver.keys.prefix}/shared"
    rec = await Recorder(receiver, key, Expression).start()
    pub = _HeldPublisher()
    try:
        for i in range(10):
            (a if i % 2 else b).publish(key, Expression(name=f"e_{i}", source="t"))
        assert a._sender is b._sender and a._sender.direct == 10
        await rec.wait_for(10, timeout=5.0)
        assert [m.name for m in rec.messages] == [f"e_{i}" for i in range(10)]
        sender = a._sender
        assert sender.put(pub, b"x" * (DIRECT_MAX + 1), owner=b)  # the thread holds it: the rest waits
        assert pub.entered.wait(5.0)
        assert sender.put(pub, b"a-1", owner=a) and sender.put(pub, b"b-1", owner=b)
        assert a.discard_pending() == 1  # a's own only
        pub.release.set()
        assert sender.flush(5.0)
        assert pub.sent == [b"x" * (DIRECT_MAX + 1), b"b-1"]
        await a.close()  # b still publishes through the session's sender
        b.publish(key, Expression(name="after", source="t"))
        await rec.wait_for(11, timeout=5.0)
        assert rec.messages[-1].name == "after"
    finally:
        pub.release.set()
        await a.close()
        await b.close()
