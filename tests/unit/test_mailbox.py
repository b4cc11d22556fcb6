"""The one thread -> asyncio hand-over: queue policies and arrival order.

The Mailbox is driven directly: entries are posted (from a real foreign thread where the
test is about threads), then the consumer runs and we look at what was delivered.
"""

import asyncio
import threading

from structlog.testing import capture_logs

from minibus.bus import BusStats, Mailbox, Policy, Subscription, waiting
from minibus.log import get_logger


class FakeBus:
    """Just enough of a Bus for Subscription."""

    def __init__(self):
        self._subs = set()


def make_sub(policy, maxsize=10, name="a"):
    return Subscription(FakeBus(), f"k/{name}", None, lambda *_: None, policy, maxsize)


async def drain(mailbox, delivered, until):
    """Run the consumer until ``until()`` or 1 s, then stop it."""

    async def deliver(sub, item, key):
        delivered.append((key, item))

    task = asyncio.create_task(mailbox.run(deliver))
    try:
        await settle()  # the consumer's first turns, whatever ``until`` says
        await waiting.until(until, 1.0, interval=0.005)
    finally:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)


async def settle():
    for _ in range(5):
        await asyncio.sleep(0)  # a few turns of the loop


async def test_latest_keeps_only_the_newest_pending_sample():
    stats = BusStats()
    mailbox = Mailbox(asyncio.get_running_loop(), stats, get_logger())
    sub = make_sub(Policy.LATEST)
    for i in range(5):
        mailbox.post(sub, i, "k/a")
    await settle()
    assert sub.pending == 1
    delivered = []
    await drain(mailbox, delivered, lambda: len(delivered) >= 1)
    assert delivered == [("k/a", 4)]
    assert stats.dropped == 4
    assert sub.pending == 0


async def test_latest_delivers_each_sample_when_the_consumer_keeps_up():
    stats = BusStats()
    mailbox = Mailbox(asyncio.get_running_loop(), stats, get_logger())
    sub = make_sub(Policy.LATEST)
    delivered = []

    async def deliver(s, item, key):
        delivered.append(item)

    task = asyncio.create_task(mailbox.run(deliver))
    try:
        for i in range(3):
            mailbox.post(sub, i, "k/a")
            await settle()
        assert delivered == [0, 1, 2]
        assert stats.dropped == 0
    finally:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)


async def test_fifo_keeps_order_up_to_maxsize_and_drops_newer_beyond():
    stats = BusStats()
    mailbox = Mailbox(asyncio.get_running_loop(), stats, get_logger())
    sub = make_sub(Policy.FIFO, maxsize=3)
    with capture_logs() as logs:
        for i in range(5):
            mailbox.post(sub, i, "k/a")
        await settle()
    delivered = []
    await drain(mailbox, delivered, lambda: len(delivered) >= 3)
    assert [item for _, item in delivered] == [0, 1, 2]
    assert stats.dropped == 2
    overflow = [e for e in logs if e["event"] == "queue_overflow"]
    assert len(overflow) == 2 and overflow[0]["key"] == "k/a" and overflow[0]["maxsize"] == 3


async def test_fifo_accepts_again_once_drained():
    stats = BusStats()
    mailbox = Mailbox(asyncio.get_running_loop(), stats, get_logger())
    sub = make_sub(Policy.FIFO, maxsize=2)
    for i in range(3):
        mailbox.post(sub, i, "k/a")
    await settle()
    delivered = []
    await drain(mailbox, delivered, lambda: len(delivered) >= 2)
    for i in (10, 11):
        mailbox.post(sub, i, "k/a")
    await settle()
    await drain(mailbox, delivered, lambda: len(delivered) >= 4)
    assert [item for _, item in delivered] == [0, 1, 10, 11]
    assert stats.dropped == 1


async def test_arrival_order_is_kept_across_subscriptions():
    # a1 b1 a2 c1 b2 a3 posted from a Zenoh-like foreign thread, delivered in that order
    stats = BusStats()
    mailbox = Mailbox(asyncio.get_running_loop(), stats, get_logger())
    subs = {n: make_sub(Policy.FIFO, name=n) for n in "abc"}
    order = ["a1", "b1", "a2", "c1", "b2", "a3"]

    def zenoh_thread():
        for item in order:
            mailbox.post(subs[item[0]], item, f"k/{item[0]}")

    thread = threading.Thread(target=zenoh_thread)
    thread.start()
    await asyncio.to_thread(thread.join, 2.0)
    delivered = []
    await drain(mailbox, delivered, lambda: len(delivered) >= len(order))
    assert [item for _, item in delivered] == order
    assert [key for key, _ in delivered] == [f"k/{i[0]}" for i in order]


async def test_a_superseded_latest_sample_gives_up_its_place_in_the_order():
    # s1 (latest) c1 s2 (latest): s1 is dropped, s2 keeps its own arrival position
    stats = BusStats()
    mailbox = Mailbox(asyncio.get_running_loop(), stats, get_logger())
    sensor, command = make_sub(Policy.LATEST, name="s"), make_sub(Policy.FIFO, name="c")
    mailbox.post(sensor, "s1", "k/s")
    mailbox.post(command, "c1", "k/c")
    mailbox.post(sensor, "s2", "k/s")
    await settle()
    delivered = []
    await drain(mailbox, delivered, lambda: len(delivered) >= 2)
    assert [item for _, item in delivered] == ["c1", "s2"]
    assert stats.dropped == 1


async def test_handlers_run_one_at_a_time():
    stats = BusStats()
    mailbox = Mailbox(asyncio.get_running_loop(), stats, get_logger())
    sub = make_sub(Policy.FIFO)
    running, overlaps, done = [0], [0], []

    async def deliver(s, item, key):
        running[0] += 1
        overlaps[0] = max(overlaps[0], running[0])
        await asyncio.sleep(0.01)  # a handler that takes time: the next must wait for it
        running[0] -= 1
        done.append(item)

    for i in range(4):
        mailbox.post(sub, i, "k/a")
    task = asyncio.create_task(mailbox.run(deliver))
    try:
        await waiting.until(lambda: len(done) == 4, 5.0)
    finally:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
    assert done == [0, 1, 2, 3]
    assert overlaps[0] == 1


async def test_closed_mailbox_ignores_late_posts():
    stats = BusStats()
    mailbox = Mailbox(asyncio.get_running_loop(), stats, get_logger())
    sub = make_sub(Policy.FIFO)
    mailbox.post(sub, 1, "k/a")
    mailbox.close()
    mailbox.post(sub, 2, "k/a")
    await settle()
    delivered = []
    await drain(mailbox, delivered, lambda: True)  # one consumer pass
    assert delivered == []


def test_post_after_the_loop_closed_does_not_raise():
    loop = asyncio.new_event_loop()
    mailbox = Mailbox(loop, BusStats(), get_logger())
    loop.close()
    mailbox.post(make_sub(Policy.FIFO), 1, "k/a")  # a Zenoh thread racing the shutdown


async def test_an_idle_consumer_hands_a_sync_handler_its_message_in_the_drain():
    # direct hand-over: delivered by the drain itself, the consumer task never wakes for it
    loop = asyncio.get_running_loop()
    delivered, woken = [], []
    mailbox = Mailbox(loop, BusStats(), get_logger(), direct=lambda sub, item, key: delivered.append((key, item)))
    sub = make_sub(Policy.FIFO)

    async def deliver(s, item, key):  # the queued path: must not be taken here
        woken.append(item)

    task = asyncio.create_task(mailbox.run(deliver))
    try:
        await settle()  # the consumer is now waiting, idle
        thread = threading.Thread(target=lambda: [mailbox.post(sub, i, "k/a") for i in range(3)])
        thread.start()
        await asyncio.to_thread(thread.join, 2.0)
        await waiting.until(lambda: len(delivered) == 3, 5.0)
        assert delivered == [("k/a", 0), ("k/a", 1), ("k/a", 2)]
        assert woken == []
    finally:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)


async def test_an_awaitable_a_sync_handler_returns_is_awaited_before_the_next_message():
    loop = asyncio.get_running_loop()
    trace = []

    async def slow(item):
        await asyncio.sleep(0.02)  # an awaitable that takes time: "b" must wait for it
        trace.append(f"{item} done")

    def direct(sub, item, key):
        trace.append(f"{item} start")
        return slow(item) if item == "a" else None

    async def deliver(s, item, key):
        rest = direct(s, item, key)
        if rest is not None:
            await rest

    mailbox = Mailbox(loop, BusStats(), get_logger(), direct=direct)
    sub = make_sub(Policy.FIFO)
    task = asyncio.create_task(mailbox.run(deliver))
    try:
        await settle()
        mailbox.post(sub, "a", "k/a")
        mailbox.post(sub, "b", "k/a")
        await waiting.until(lambda: len(trace) == 3, 5.0)
        assert trace == ["a start", "a done", "b start"]
    finally:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)


async def test_a_post_from_the_loops_own_thread_does_not_write_the_self_pipe(monkeypatch):
    loop = asyncio.get_running_loop()
    threadsafe = []
    original = loop.call_soon_threadsafe
    mailbox = Mailbox(loop, BusStats(), get_logger())

    def spy(callback, *args):
        if callback == mailbox._drain:
            threadsafe.append(callback)
        return original(callback, *args)

    monkeypatch.setattr(loop, "call_soon_threadsafe", spy)
    sub = make_sub(Policy.FIFO)
    mailbox.post(sub, 1, "k/a")  # as a publisher in this process's loop (one session, local delivery)
    await settle()
    assert threadsafe == [] and mailbox.pending() == 1
    thread = threading.Thread(target=lambda: mailbox.post(sub, 2, "k/a"))  # a Zenoh thread
    thread.start()
    await asyncio.to_thread(thread.join, 2.0)
    await settle()
    assert len(threadsafe) == 1 and mailbox.pending() == 2
