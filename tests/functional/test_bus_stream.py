"""Stream subscriptions (``Bus.subscribe(..., stream=True)``) over a real router.

A stream subscription reads a Zenoh channel on a thread of its own and hands batches to
the loop: its own messages keep their order, and it is validated, bounded and counted like
any subscription. The slow-loop tests block the loop's thread on purpose (``time.sleep`` or
a blocking wait in the loop) while Zenoh delivers a burst: the reader must keep Zenoh's
channel drained meanwhile, or the session's receiving thread would stop for every
subscription.
"""

from __future__ import annotations

import asyncio
import threading

import zenoh

from minibus.bus import Policy
from minibus.bus import stream as stream_mod
from minibus.bus.schemas import Stimulus, Vocabulary
from minibus.testing import poll_until, routed, sync, wait_until

VOCAB = Vocabulary(stimuli=frozenset({"broccoli"}))


def readers() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name.endswith("-stream-reader")]


def payloads(n: int, start: int = 0) -> list[bytes]:
    return [Stimulus(name="broccoli", present=True, step=i).model_dump_json().encode() for i in range(start, start + n)]


def raw_publisher(router, key: str):
    """A plain zenoh publisher on a session of its own (puts from the test's thread, so
    they go on while the loop is blocked), and the session."""
    session = router.session()
    return session, session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)


async def test_a_stream_keeps_its_own_order_under_a_burst_of_thousands(router):
    sender, receiver = await router.bus(vocabulary=VOCAB), await router.bus(vocabulary=VOCAB)
    n = 6000
    keys = [f"{receiver.keys.prefix}/burst/{i}" for i in range(3)]  # one wildcard, three keys
    seen: list[tuple[int, str]] = []
    sub = receiver.subscribe(
        f"{receiver.keys.prefix}/burst/*",
        Stimulus,
        lambda m, k: seen.append((m.step, k)),
        maxsize=n,
        with_key=True,
        stream=True,
    )
    assert sub.reader is not None and sub.reader.alive
    await sync(receiver)
    for step in range(n):
        sender.publish(keys[step % 3], Stimulus(name="broccoli", present=True, step=step))
    await wait_until(lambda: len(seen) >= n, 10, f"{n} messages", seen=lambda: len(seen))
    assert [s for s, _ in seen] == list(range(n))  # every one, in publication order, across its keys
    assert all(k == keys[s % 3] for s, k in seen)  # each with its own key
    assert receiver.stats.msgs_in == n and receiver.stats.dropped == 0 and receiver.stats.rejected == 0


async def test_fifo_overflow_is_dropped_and_counted_and_never_blocks_zenoh(router):
    receiver = await router.bus(vocabulary=VOCAB)
    key = f"{receiver.keys.prefix}/flood"
    marker_key = f"{receiver.keys.prefix}/marker"
    got: list[int] = []
    maxsize, n = 50, 4 * stream_mod.CHANNEL  # far more than Zenoh's channel and the queue hold
    receiver.subscribe(key, Stimulus, lambda m: got.append(m.step), maxsize=maxsize, stream=True)
    # an inline callback on the same session: it runs on Zenoh's receiving thread, which a
    # full channel would block behind the flood
    marker = threading.Event()
    msub = receiver.session.declare_subscriber(
        marker_key, zenoh.handlers.Callback(lambda s: marker.set(), indirect=False)
    )
    session, pub = raw_publisher(router, key)
    await sync(receiver)
    await routed(session, key)
    await routed(session, marker_key)
    try:
        for p in payloads(n):
            pub.put(p)
        session.put(marker_key, b"after")  # the same link as the flood, after it
        # the loop is blocked here (a slow loop): nothing is accepted, the reader drains
        arrived = marker.wait(10)
        assert arrived, "Zenoh's receiving thread was blocked by the stream's channel"
        await wait_until(
            lambda: receiver.stats.msgs_in + receiver.stats.dropped >= n,
            10,
            "every sample delivered or dropped",
            seen=lambda: (receiver.stats.msgs_in, receiver.stats.dropped),
        )
        await asyncio.sleep(0.1)  # nothing more comes: an absence is waited for with time
    finally:
        msub.undeclare()
    assert receiver.stats.msgs_in + receiver.stats.dropped == n
    assert receiver.stats.dropped >= n - maxsize - stream_mod.CHANNEL > 0  # counted, not queued
    assert maxsize <= len(got) == receiver.stats.msgs_in
    assert got == sorted(got) and got[:maxsize] == list(range(maxsize))  # FIFO: the oldest kept, in order


async def test_latest_keeps_the_newest_of_a_burst(router):
    receiver = await router.bus(vocabulary=VOCAB)
    key = f"{receiver.keys.prefix}/sensor"
    got: list[int] = []
    sub = receiver.subscribe(key, Stimulus, lambda m: got.append(m.step), policy=Policy.LATEST, stream=True)
    session, pub = raw_publisher(router, key)
    await sync(receiver)
    await routed(session, key)
    n = 2000
    for p in payloads(n):
        pub.put(p)
    # the loop is blocked while the burst arrives: the reader has taken every sample, of
    # which only the newest may wait
    handover = sub.handover
    poll_until(
        lambda: handover._dropped + handover.pending() >= n,
        30,
        "the burst read",
        seen=lambda: (handover._dropped, handover.pending()),
    )
    await wait_until(lambda: got and got[-1] == n - 1, 5, "the newest sample", seen=lambda: got[-5:])
    await asyncio.sleep(0.1)  # nothing more comes: an absence is waited for with time
    assert got[-1] == n - 1 and got == sorted(got)
    assert len(got) <= 3  # the newest, give or take what arrived as the loop woke up
    assert receiver.stats.dropped == n - len(got) and receiver.stats.msgs_in == len(got)


async def test_invalid_payloads_of_a_stream_are_rejected_and_counted(router):
    sender, receiver = await router.bus(), await router.bus(vocabulary=VOCAB)
    key = f"{receiver.keys.prefix}/stimulus/x"
    got: list[int] = []
    receiver.subscribe(key, Stimulus, lambda m: got.append(m.step), stream=True)
    await sync(receiver)
    bad = [
        b"{not json",
        b'{"name": "broccoli"}',
        Stimulus(name="broccoli", present=True).model_dump_json().replace("broccoli", "spinach"),
    ]
    for i in range(30):
        sender.publish_raw(key, bad[i % 3])
        sender.publish(key, Stimulus(name="broccoli", present=True, step=i))
    await wait_until(lambda: len(got) >= 30, 5, "30 valid messages", seen=lambda: got)
    assert got == list(range(30))
    assert receiver.stats.rejected == 30 and receiver.stats.msgs_in == 30
    assert "spinach" in receiver.last_reason  # the last reject's reason


async def test_an_oversize_payload_is_refused_uncopied(router):
    sender, receiver = await router.bus(), await router.bus(vocabulary=VOCAB)
    receiver.max_payload = 512
    key = f"{receiver.keys.prefix}/big"
    got, decoded = [], []
    decode = receiver.decode

    def spy(k, payload, model):  # what crossed into the loop: bytes, or only the size
        decoded.append(payload)
        return decode(k, payload, model)

    receiver.decode = spy
    receiver._mailbox._decode = spy
    receiver.subscribe(key, Stimulus, got.append, stream=True)
    await sync(receiver)
    sender.publish_raw(key, b"x" * 100_000)
    sender.publish(key, Stimulus(name="broccoli", present=True, step=7))
    await wait_until(lambda: got, 5, "the valid message")
    assert [m.step for m in got] == [7] and receiver.stats.rejected == 1
    assert not isinstance(decoded[0], bytes) and len(decoded[0]) == 100_000  # its size, not its bytes
    assert "over the 512-byte cap" in receiver.last_reason


async def test_close_ends_the_reader_thread_and_a_closed_stream_delivers_nothing(router):
    sender, receiver = await router.bus(vocabulary=VOCAB), await router.bus(vocabulary=VOCAB)
    before = len(readers())
    key = f"{receiver.keys.prefix}/s"
    got: list[int] = []
    sub = receiver.subscribe(key, Stimulus, lambda m: got.append(m.step), stream=True)
    other = receiver.subscribe(f"{key}2", Stimulus, lambda m: got.append(m.step), stream=True)
    assert len(readers()) == before + 2
    await sync(receiver)
    sender.publish(key, Stimulus(name="broccoli", present=True, step=1))
    await wait_until(lambda: got == [1], 5, "the first message", seen=lambda: got)
    sub.close()  # one subscription of a live bus
    assert len(readers()) == before + 1
    for step in range(2, 200):
        sender.publish(key, Stimulus(name="broccoli", present=True, step=step))
    await sync(sender)
    await asyncio.sleep(0.3)  # nothing comes: an absence is waited for with time
    assert got == [1]
    await receiver.close()  # the whole bus: its last reader ends too
    assert len(readers()) == before
    assert other.reader is None and receiver.pending() == 0
    sender.publish(f"{key}2", Stimulus(name="broccoli", present=True, step=500))
    await asyncio.sleep(0.3)  # nothing comes: an absence is waited for with time
    assert got == [1]


async def test_a_failing_reader_is_logged_and_ends_without_raising(router):
    receiver = await router.bus(vocabulary=VOCAB)
    errors = []
    old = threading.excepthook
    threading.excepthook = lambda args: errors.append(args)  # an exception raised into nowhere
    try:

        def broken(sample):
            raise ValueError("convert failed")

        logs = []

        class Log:
            def error(self, event, **kw):
                logs.append((event, kw))

            def warning(self, event, **kw):
                logs.append((event, kw))

        key, marker_key = f"{receiver.keys.prefix}/r", f"{receiver.keys.prefix}/marker"
        reader = stream_mod.ChannelReader(receiver.session, key, broken, lambda b: None, log=Log(), name="test")
        marker = threading.Event()
        msub = receiver.session.declare_subscriber(
            marker_key, zenoh.handlers.Callback(lambda s: marker.set(), indirect=False)
        )
        session, pub = raw_publisher(router, key)
        await sync(receiver)
        await routed(session, key)
        await routed(session, marker_key)
        pub.put(b"1")
        await wait_until(lambda: not reader.alive, 5, "the reader to end")
        # its subscriber is gone with it: more than the channel holds cannot block Zenoh's thread
        for _ in range(3 * stream_mod.CHANNEL):
            pub.put(b"2")
        session.put(marker_key, b"after")
        assert marker.wait(10), "Zenoh's receiving thread blocked by a dead reader's channel"
        msub.undeclare()
        assert reader.close() is True
    finally:
        threading.excepthook = old
    assert errors == []
    assert isinstance(reader.error, ValueError)
    assert logs and logs[0][0] == "stream_reader_failed" and "convert failed" in logs[0][1]["error"]
