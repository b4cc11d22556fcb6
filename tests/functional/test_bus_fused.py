"""The drain's own hand-over (``Mailbox._drain``'s fused path): a remote message for a sync
handler, while the consumer is idle, is validated and handed to its handler by the drain
itself. It must behave as the general path (``Mailbox._accept``, then the consumer) does:
order, awaitables, ``with_key``, guard and size rejects, policies while busy, a closed
mailbox."""

from __future__ import annotations

import asyncio

from minibus.bus import Mailbox, Policy
from minibus.bus.schemas import Stimulus, Vocabulary
from minibus.testing import routed, wait_until

VOCAB = Vocabulary(stimuli=frozenset({"broccoli"}))


def stim(step: int) -> Stimulus:
    return Stimulus(name="broccoli", present=True, step=step)


async def test_an_idle_consumer_is_skipped_for_a_remote_message(router, monkeypatch):
    sender, receiver = await router.bus(vocabulary=VOCAB), await router.bus(vocabulary=VOCAB)
    got, accepted = [], []
    original = Mailbox._accept

    def counting(self, *args, **kw):
        accepted.append(args[1])
        return original(self, *args, **kw)

    monkeypatch.setattr(Mailbox, "_accept", counting)
    key = receiver.keys.stimulus("broccoli")
    receiver.subscribe(key, Stimulus, lambda m: got.append(m.step))
    await routed(sender, key)
    for step in range(5):
        sender.publish(key, stim(step))
    await wait_until(lambda: len(got) == 5, 5.0, "five messages")
    assert got == [0, 1, 2, 3, 4]
    assert accepted == []  # every one handed over by the drain itself


async def test_an_awaitable_from_a_sync_handler_is_awaited_before_the_next_message(router):
    sender, receiver = await router.bus(vocabulary=VOCAB), await router.bus(vocabulary=VOCAB)
    events = []
    key = receiver.keys.stimulus("broccoli")

    def handler(msg: Stimulus, k: str):
        events.append(f"{msg.step} start {k == key}")
        if msg.step == 0:

            async def rest():
                await asyncio.sleep(0.1)  # a busy handler (what is under test): 1 and 2 arrive meanwhile
                events.append("0 done")

            return rest()
        return None

    receiver.subscribe(key, Stimulus, handler, with_key=True)
    await routed(sender, key)
    for step in range(3):
        sender.publish(key, stim(step))
    await wait_until(lambda: len(events) == 4, 5.0, "three messages and the awaitable")
    assert events == ["0 start True", "0 done", "1 start True", "2 start True"]


async def test_guard_and_size_rejects_are_never_handed_over(router):
    sender, receiver = await router.bus(vocabulary=VOCAB), await router.bus(vocabulary=VOCAB)
    receiver.max_payload = 200
    receiver.guard = lambda m: "step 2 is implausible" if m.step == 2 else None
    got = []
    key = receiver.keys.stimulus("broccoli")
    receiver.subscribe(key, Stimulus, lambda m: got.append(m.step))
    await routed(sender, key)
    sender.publish(key, stim(1))
    sender.publish(key, stim(2))  # the guard's reject
    sender.publish_raw(key, stim(9).model_dump_json() + " " * 300)  # valid JSON, over max_payload
    sender.publish(key, stim(3))
    await wait_until(lambda: len(got) == 2 and receiver.stats.rejected == 2, 5.0, "two delivered, two rejected")
    await asyncio.sleep(0.05)  # nothing more comes: an absence is waited for with time
    assert got == [1, 3]
    assert receiver.stats.rejected == 2 and receiver.stats.msgs_in == 2


async def test_a_busy_consumer_keeps_the_policy_of_latest(router):
    sender, receiver = await router.bus(vocabulary=VOCAB), await router.bus(vocabulary=VOCAB)
    got = []
    release = asyncio.Event()
    key = receiver.keys.stimulus("broccoli")

    def handler(msg: Stimulus):
        got.append(msg.step)
        if msg.step == 0:
            return release.wait()  # the consumer is busy until released
        return None

    receiver.subscribe(key, Stimulus, handler, policy=Policy.LATEST)
    await routed(sender, key)
    sender.publish(key, stim(0))
    await wait_until(lambda: got == [0], 5.0, "the first message")
    for step in range(1, 6):
        sender.publish(key, stim(step))
    await wait_until(lambda: receiver.stats.msgs_in + receiver.stats.dropped >= 5, 5.0, "the rest taken in")
    release.set()
    await wait_until(lambda: len(got) == 2, 5.0, "the newest after the busy handler")
    await asyncio.sleep(0.05)  # nothing more comes: an absence is waited for with time
    assert got == [0, 5]  # 1-4 superseded while the consumer was busy, as on the general path


async def test_a_closed_mailbox_hands_over_nothing(router):
    receiver = await router.bus(vocabulary=VOCAB)
    got = []
    key = receiver.keys.stimulus("broccoli")
    sub = receiver.subscribe(key, Stimulus, lambda m: got.append(m.step))
    mailbox = receiver._mailbox
    await wait_until(lambda: mailbox._idle, 5.0, "the consumer idle")
    for step in range(3):  # what Zenoh's thread leaves, then the bus closes before the drain
        sub.inboxed += 1
        mailbox._inbox.append((sub, stim(step).model_dump_json().encode(), key, False))
    mailbox._closed = True
    mailbox._drain()
    assert got == [] and receiver.stats.msgs_in == 0
