"""Buses sharing one session through a LocalHub (the one-process robot's bus).

Local subscribers are served without Zenoh (validated once on publish, the object shared),
remote ones over Zenoh exactly once; every sample from another session is validated.
Real sessions on loopback (the ``router`` fixture).
"""

from __future__ import annotations

import asyncio

from minibus.bus import Bus
from minibus.bus.local import LocalHub
from minibus.bus.schemas import Stimulus, Tick, Vocabulary
from minibus.testing import Recorder, wait_until

VOCAB = Vocabulary(stimuli=frozenset({"broccoli", "water"}))


async def _hub_buses(router, n: int) -> tuple[LocalHub, list[Bus]]:
    hub = LocalHub(router._router)
    buses = []
    for _ in range(n):
        bus = Bus(router._router, "mini", VOCAB)
        bus.hub, bus.publish_thread = hub, False
        await bus.start()
        buses.append(bus)
    return hub, buses


async def test_local_delivery_is_validated_once_and_shared_in_order(router):
    hub, (pub, a, b) = await _hub_buses(router, 3)
    try:
        got_a, got_b = [], []
        a.subscribe("mini/stimulus/*", Stimulus, lambda msg, key: got_a.append((key, msg)), with_key=True)
        b.subscribe("mini/stimulus/broccoli", Stimulus, got_b.append)
        for step in range(50):
            pub.publish(
                f"mini/stimulus/{'broccoli' if step % 2 else 'water'}",
                Stimulus(name="broccoli" if step % 2 else "water", present=True, step=step),
            )
        await wait_until(
            lambda: len(got_a) >= 50 and len(got_b) >= 25,
            5,
            "every local delivery",
            seen=lambda: (len(got_a), len(got_b)),
        )
        assert [m.step for _, m in got_a] == list(range(50))  # every message once, in order
        assert [m.step for m in got_b] == list(range(1, 50, 2))
        assert got_a[1][1] is got_b[0]  # one validated object shared by the two buses
        assert got_a[0][0] == "mini/stimulus/water"
        # a message the vocabulary does not know is a reject of each bus that would get it
        pub.publish("mini/stimulus/broccoli", Stimulus(name="cake", present=True))
        await wait_until(lambda: a.stats.rejected and b.stats.rejected, 5, "a reject of each bus")
        assert a.stats.rejected == 1 and b.stats.rejected == 1 and len(got_b) == 25
        # no Zenoh publisher was declared: nobody outside listened
        assert all(p is None for p in pub._publishers.values()) and "mini/stimulus/water" in pub._publishers
    finally:
        for bus in (pub, a, b):
            await bus.close()
        hub.close()


async def test_remote_subscribers_get_each_message_once_and_remote_samples_are_validated(router):
    hub, (pub, local) = await _hub_buses(router, 2)
    remote = await router.bus(vocabulary=VOCAB)
    try:
        seen_local: list[Stimulus] = []
        local.subscribe("mini/stimulus/*", Stimulus, seen_local.append)
        outside = await Recorder(remote, "mini/stimulus/*", Stimulus).start()
        # the hub learns of the remote subscriber through Zenoh
        await wait_until(lambda: hub.remote, 5, "the hub to see the remote subscriber")
        assert hub.remote
        assert local.wants("mini/health/x")  # someone outside listens to the robot's keys
        for step in range(20):
            pub.publish("mini/stimulus/water", Stimulus(name="water", present=True, step=step))
        await outside.wait_for(20, timeout=5)
        await wait_until(lambda: len(seen_local) >= 20, 5, "every local delivery", seen=lambda: len(seen_local))
        await asyncio.sleep(0.2)  # no second copy comes: an absence is waited for with time
        assert [m.step for m in outside.messages] == list(range(20))  # once each, in order
        assert [m.step for m in seen_local] == list(range(20))  # not twice (Zenoh + hub)
        # from another session: validated on arrival (an unknown name is refused)
        remote.publish_raw("mini/stimulus/water", b'{"name": "cake", "present": true}')
        remote.publish("mini/stimulus/water", Stimulus(name="water", present=False, step=99))
        await wait_until(lambda: seen_local[-1].step == 99, 5, "the remote sample")
        assert seen_local[-1].step == 99 and local.stats.rejected == 1
    finally:
        for bus in (pub, local):
            await bus.close()
        hub.close()


async def test_a_hub_knows_when_nothing_can_hear_a_key(router):
    hub, (pub, ticks) = await _hub_buses(router, 2)
    try:
        assert not hub.remote and not pub.wants("mini/health/dopamine")  # a heartbeat nobody hears
        got: list[Tick] = []
        ticks.subscribe("mini/clock/tick/0", Tick, got.append)
        assert pub.wants("mini/clock/tick/0") and not pub.wants("mini/clock/tick/1")
        pub.publish("mini/clock/tick/0", Tick(step=0, t=0.0, dt=1.0, mode="sim"))
        await wait_until(lambda: got, 5, "the tick")
        assert len(got) == 1
    finally:
        for bus in (pub, ticks):
            await bus.close()
        hub.close()


def test_only_messages_without_vocabulary_checks_skip_validation_on_publish():
    """A message whose fields the vocabulary checks must be validated with it even when
    this process built it (its constructor cannot see the vocabulary); the others need not."""
    from minibus.bus import schemas
    from minibus.bus.local import self_valid

    assert self_valid(schemas.Tick) and self_valid(schemas.TickAck) and self_valid(schemas.Health)
    for cls in (
        schemas.Stimulus,
        schemas.Motivation,
        schemas.Decision,
        schemas.Dopamine,
        schemas.HomeostasisState,
        schemas.ActionCommand,
        schemas.ActionStatus,
        schemas.Perception,
    ):
        assert not self_valid(cls), cls.__name__


async def test_subscriptions_made_or_closed_after_a_key_was_routed_are_seen(router):
    hub, (pub, a, b) = await _hub_buses(router, 3)
    try:
        first, later = [], []
        a.subscribe("mini/clock/tick/0", Tick, first.append)
        pub.publish("mini/clock/tick/0", Tick(step=0, t=0.0, dt=1.0, mode="sim"))  # routes the key
        sub = b.subscribe("mini/clock/tick/*", Tick, later.append)
        pub.publish("mini/clock/tick/0", Tick(step=1, t=1.0, dt=1.0, mode="sim"))
        await wait_until(lambda: len(first) >= 2 and later, 5, "tick 1 delivered to both")
        sub.close()
        pub.publish("mini/clock/tick/0", Tick(step=2, t=2.0, dt=1.0, mode="sim"))
        await wait_until(lambda: len(first) >= 3, 5, "tick 2")
        await asyncio.sleep(0.05)  # and not to the closed one: an absence is waited for with time
        assert [t.step for t in first] == [0, 1, 2] and [t.step for t in later] == [1]
    finally:
        for bus in (pub, a, b):
            await bus.close()
        hub.close()
