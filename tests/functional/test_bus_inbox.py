"""Samples Zenoh's threads leave for a busy loop are bounded (``Mailbox.INBOX_MAX``,
``INBOX_BYTES``): a flood faster than the loop validates is dropped and counted on Zenoh's
thread, not queued without end (the policies apply only once a sample is accepted).

The floods are put with ``BLOCK`` congestion control, as the bus puts: Zenoh's default for
a put drops when the session's transmit queue is full, which a loaded machine makes happen,
and what is under test is the receiver's bound, not Zenoh's transport. The waits of a
frozen loop are :func:`~minibus.testing.poll_until` (the loop must not run meanwhile)."""

from __future__ import annotations

import asyncio
import time

import zenoh

from minibus.bus import Mailbox
from minibus.bus.schemas import Stimulus, Vocabulary
from minibus.testing import poll_until, wait_until

VOCAB = Vocabulary(stimuli=frozenset({"broccoli"}))
#: s a frozen loop waits for Zenoh's threads to deliver a flood (a loaded machine is slow)
ARRIVAL = 30.0


def _publisher(bus, key: str):
    """A raw publisher of ``key`` that never drops a put (the bus's own congestion control)."""
    return bus.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)


async def _route(pub, payload: bytes, seen: list, timeout: float = 10.0) -> None:
    """Put ``payload`` until the subscriber got it (a put before the route exists is lost)."""
    deadline = time.monotonic() + timeout
    while not seen:
        assert time.monotonic() < deadline, "no route to the subscriber"
        pub.put(payload)
        await asyncio.sleep(0.02)  # the pace of the puts until one is heard


async def _flood_a_frozen_loop(router, monkeypatch, n: int, **bounds) -> tuple:
    for name, value in bounds.items():
        monkeypatch.setattr(Mailbox, name, value)
    sender, receiver = await router.bus(vocabulary=VOCAB), await router.bus(vocabulary=VOCAB)
    key = f"{receiver.keys.prefix}/stimulus/flood"
    got = []
    receiver.subscribe(key, Stimulus, lambda msg: got.append(msg.step), maxsize=10 * n)
    pub = _publisher(sender, key)
    payloads = [Stimulus(name="broccoli", present=True, step=i).model_dump_json().encode() for i in range(n)]
    await _route(pub, payloads[0], got)
    del got[:]  # the route's (one or a few step 0): only the flood's below
    mailbox = receiver._mailbox
    peak = peak_bytes = 0
    for p in payloads[1:]:  # the loop does nothing meanwhile: only Zenoh's threads post
        pub.put(p)

    def arrived() -> bool:  # still frozen: everything arrives, the peaks are watched meanwhile
        nonlocal peak, peak_bytes
        peak = max(peak, len(mailbox._inbox))
        peak_bytes = max(peak_bytes, mailbox._posted_bytes - mailbox._taken_bytes)
        return len(mailbox._inbox) + mailbox.overrun >= n - 1

    poll_until(
        arrived,
        ARRIVAL,
        "the flood in the inbox or dropped",
        seen=lambda: (len(mailbox._inbox), mailbox.overrun),
        interval=0.01,
    )
    await wait_until(lambda: not mailbox._inbox, 5, "the drain")
    await wait_until(
        lambda: len(got) + receiver.stats.dropped >= n - 1,
        5,
        "every sample handled or dropped",
        seen=lambda: (len(got), receiver.stats.dropped),
    )
    pub.undeclare()
    return receiver, got, peak, peak_bytes


async def test_a_flood_into_a_frozen_loop_is_bounded_in_samples_dropped_and_counted(router, monkeypatch):
    n = 3000
    receiver, got, peak, _ = await _flood_a_frozen_loop(router, monkeypatch, n, INBOX_MAX=500)
    assert peak <= 500, f"{peak} samples waited for the loop"
    assert len(got) <= 500 and got == sorted(got)  # what was kept, in order
    assert receiver.stats.dropped >= n - 1 - 500 - 5  # the rest dropped and counted
    assert receiver.stats.dropped + len(got) == n - 1


async def test_the_inbox_is_bounded_in_bytes_too(router, monkeypatch):
    n = 2000
    size = len(Stimulus(name="broccoli", present=True, step=1999).model_dump_json())
    receiver, got, peak, peak_bytes = await _flood_a_frozen_loop(router, monkeypatch, n, INBOX_BYTES=100 * size)
    assert peak_bytes <= 100 * size + size + Mailbox.ENTRY_COST, f"{peak_bytes} bytes ({peak} samples) waited"
    assert receiver.stats.dropped + len(got) == n - 1 and len(got) <= 120
    mailbox = receiver._mailbox
    assert mailbox._posted_bytes == mailbox._taken_bytes  # all taken: the count is exact


async def test_a_flood_on_one_key_does_not_crowd_another_keys_samples_out(router, monkeypatch):
    monkeypatch.setattr(Mailbox, "INBOX_MAX", 10_000)
    sender, receiver = await router.bus(vocabulary=VOCAB), await router.bus(vocabulary=VOCAB)
    flood_key, tick_key = f"{receiver.keys.prefix}/stimulus/flood", f"{receiver.keys.prefix}/stimulus/tick"
    flood, ticks = [], []
    sub = receiver.subscribe(flood_key, Stimulus, lambda msg: flood.append(msg.step))  # maxsize 1024
    tsub = receiver.subscribe(tick_key, Stimulus, lambda msg: ticks.append(msg.step))
    fpub, tpub = _publisher(sender, flood_key), _publisher(sender, tick_key)
    one = Stimulus(name="broccoli", present=True, step=0).model_dump_json().encode()
    await _route(fpub, one, flood)
    await _route(tpub, one, ticks)
    mailbox = receiver._mailbox
    ticked = tsub.inboxed
    for i in range(1, 5000):  # the loop frozen: 5,000 on the flooded key, then one on the other
        fpub.put(Stimulus(name="broccoli", present=True, step=i).model_dump_json().encode())
    tpub.put(Stimulus(name="broccoli", present=True, step=1).model_dump_json().encode())
    poll_until(
        lambda: mailbox.overrun + sub.inboxed - sub.drained >= 4999,
        ARRIVAL,
        "the flood",
        seen=lambda: (mailbox.overrun, sub.inboxed - sub.drained),
        interval=0.01,
    )
    poll_until(lambda: tsub.inboxed > ticked, ARRIVAL, "the other key's sample in the inbox", interval=0.01)
    assert sub.inboxed - sub.drained <= sub.inbox_max == 1024
    await wait_until(lambda: 1 in ticks, 5, "the other key's sample")
    fpub.undeclare()
    tpub.undeclare()


async def test_oversize_payloads_count_against_their_keys_bound(router, monkeypatch):
    """Payloads over the cap cross into the loop as their size only: they still take their
    key's room (they filled the whole inbox and crowded out another key's tick)."""
    monkeypatch.setattr(Mailbox, "INBOX_MAX", 3000)
    sender, receiver = await router.bus(vocabulary=VOCAB), await router.bus(vocabulary=VOCAB)
    receiver.max_payload = 200
    big_key, tick_key = f"{receiver.keys.prefix}/stimulus/big", f"{receiver.keys.prefix}/stimulus/tick"
    ticks = []
    sub = receiver.subscribe(big_key, Stimulus, lambda msg: None)  # maxsize 1024
    tsub = receiver.subscribe(tick_key, Stimulus, lambda msg: ticks.append(msg.step))
    bpub, tpub = _publisher(sender, big_key), _publisher(sender, tick_key)
    await _route(tpub, Stimulus(name="broccoli", present=True, step=0).model_dump_json().encode(), ticks)
    ticked = tsub.inboxed
    for _ in range(5000):  # the loop frozen meanwhile
        bpub.put(b"x" * 1000)
    tpub.put(Stimulus(name="broccoli", present=True, step=1).model_dump_json().encode())
    mailbox = receiver._mailbox
    poll_until(
        lambda: mailbox.overrun + sub.inboxed - sub.drained >= 5000,
        ARRIVAL,
        "the flood",
        seen=lambda: (mailbox.overrun, sub.inboxed - sub.drained),
        interval=0.01,
    )
    poll_until(lambda: tsub.inboxed > ticked, ARRIVAL, "the tick in the inbox beside the flood", interval=0.01)
    assert sub.inboxed - sub.drained <= 1024
    await wait_until(lambda: 1 in ticks, 5, "the other key's tick")
    bpub.undeclare()
    tpub.undeclare()


async def test_a_flood_of_queries_is_bounded_and_each_one_answered(router):
    """Queries waiting for a frozen loop took no bound (3,000 queued); beyond their
    subscription's bound they are answered at once, with nothing."""
    import zenoh

    from minibus.bus.schemas import Health

    asker, service = router.session(), await router.bus(vocabulary=VOCAB)
    key = f"{service.keys.prefix}/health/victim"
    service.declare_queryable(key, lambda: Health(service="victim", pid=1, host="h", started_at=0.0, uptime=0.0))
    assert await service.query(key, Health)  # the route exists (the loop answers it)
    mailbox = service._mailbox
    finals = []
    for _ in range(3000):  # the loop frozen meanwhile
        asker.get(
            key, zenoh.handlers.Callback(lambda reply: None, lambda: finals.append(1), indirect=False), timeout=10.0
        )
    poll_until(
        lambda: len(mailbox._inbox) + mailbox.overrun >= 3000,
        ARRIVAL,
        "every query in the inbox or dropped",
        seen=lambda: (len(mailbox._inbox), mailbox.overrun),
        interval=0.01,
    )
    assert len(mailbox._inbox) <= 1024
    dropped = mailbox.overrun
    assert dropped >= 3000 - 1024
    # the dropped ones are ended at once (the loop still frozen), not left to their 10 s timeout
    poll_until(
        lambda: len(finals) >= dropped, 5.0, "the dropped queries ended", seen=lambda: len(finals), interval=0.01
    )
    await wait_until(lambda: len(finals) == 3000, 10, "every query answered once the loop ran")
