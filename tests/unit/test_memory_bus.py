"""The in-memory bus: the delivery a service's handlers see on the real one, with no router."""

from __future__ import annotations

import asyncio

import pytest

from minibus.bus import Policy
from minibus.bus.schemas import ActionStatus, Expression, Feedback, Health, HomeostasisState, Tick, Vocabulary
from minibus.bus.trust import TrustSettings, guard
from minibus.config.spec import RobotSpec
from minibus.testing import MemoryHub, build_service
from services.homeostasis import HomeostasisService
from services.perception import PerceptionService

VOCABULARY = Vocabulary(
    actions=frozenset({"eat", "play"}), stimuli=frozenset({"broccoli"}), processes=frozenset({"hunger"})
)


def expression(name: str, n: int = 0) -> Expression:
    return Expression(name=name, source="test", t=float(n))


async def started(hub: MemoryHub, name: str = "svc"):
    bus = hub.bus(name)
    await bus.start()
    return bus


async def test_handlers_run_one_at_a_time_in_arrival_order_across_subscriptions():
    hub = MemoryHub()
    bus = await started(hub)
    k = bus.keys
    seen: list[tuple[str, str]] = []
    running = 0

    async def slow(msg: Expression) -> None:
        nonlocal running
        running += 1
        assert running == 1, "two handlers ran at once"
        await asyncio.sleep(0)
        seen.append(("expression", msg.name))
        running -= 1

    bus.subscribe(k.expression(), Expression, slow)
    bus.subscribe(k.action_status("*"), ActionStatus, lambda m: seen.append(("status", m.action)))
    hub.publish(k.expression(), expression("a"))
    hub.publish(k.action_status("eat"), ActionStatus(action="eat", state="running"))
    hub.publish(k.expression(), expression("b"))
    hub.publish(k.action_status("play"), ActionStatus(action="play", state="idle"))
    await hub.settle()
    assert seen == [("expression", "a"), ("status", "eat"), ("expression", "b"), ("status", "play")]
    assert bus.stats.msgs_in == 4
    await bus.close()


async def test_what_a_bus_publishes_is_recorded_in_order_and_reaches_its_subscribers():
    hub = MemoryHub()
    talker, listener = await started(hub, "talker"), await started(hub, "listener")
    k = talker.keys
    heard: list[str] = []
    listener.subscribe(k.expression(), Expression, lambda m: heard.append(m.name))
    for name in ("one", "two", "three"):
        talker.publish(k.expression(), expression(name))
    talker.publish(
        k.decision(),
        Health(
            service="x",
            pid=1,
            host="h",
            started_at=0.0,
            uptime=0.0,
            msgs_in=0,
            msgs_out=0,
            rejected=0,
            dropped=0,
            errors=0,
            restarts=0,
            state="running",
        ),
    )
    hub.publish(k.expression(), expression("from_test"))
    await hub.settle()
    assert heard == ["one", "two", "three", "from_test"]
    assert [(p.key.rsplit("/", 1)[-1], getattr(p.msg, "name", None)) for p in talker.published] == [
        ("expression", "one"),
        ("expression", "two"),
        ("expression", "three"),
        ("decision", None),
    ]
    assert listener.published == [] and talker.stats.msgs_out == 4
    assert [p.source for p in hub.published] == ["talker"] * 4 + ["test"]
    assert [m.name for m in hub.of(k.expression(), Expression)] == ["one", "two", "three", "from_test"]
    await talker.close()
    await listener.close()


async def test_invalid_payloads_and_unknown_names_are_rejects_counted_never_handled():
    hub = MemoryHub(vocabulary=VOCABULARY)
    bus = await started(hub)
    k = bus.keys
    got: list[ActionStatus] = []
    bus.subscribe(k.action_status("*"), ActionStatus, got.append)
    hub.publish(k.action_status("dance"), ActionStatus(action="dance", state="running"))  # not in the vocabulary
    await hub.settle()
    assert bus.stats.rejected == 1 and "unknown action 'dance'" in bus.last_reason
    hub.publish_raw(k.action_status("eat"), b"{not json")
    await hub.settle()
    assert bus.stats.rejected == 2 and "JSON" in bus.last_reason
    hub.publish_raw(k.action_status("eat"), b'{"action": "eat", "state": "flying"}')
    hub.publish(k.action_status("eat"), ActionStatus(action="eat", state="running"))
    await hub.settle()
    assert [m.action for m in got] == ["eat"]
    assert bus.stats.rejected == 3 and bus.stats.msgs_in == 1
    await bus.close()


async def test_the_trust_guard_of_the_bus_rejects_implausible_messages():
    hub = MemoryHub()
    bus = await started(hub)
    bus.guard = guard(TrustSettings(max_reward=10.0), lambda: None)
    got: list[float] = []
    bus.subscribe(bus.keys.feedback(), Feedback, lambda m: got.append(m.reward))
    hub.publish(bus.keys.feedback(), Feedback(gesture="caress", reward=1e6))
    hub.publish(bus.keys.feedback(), Feedback(gesture="caress", reward=2.0))
    await hub.settle()
    assert got == [2.0] and bus.stats.rejected == 1
    assert "reward" in bus.last_reason
    await bus.close()


async def test_a_message_invalid_against_its_own_model_is_kept_with_its_error():
    hub = MemoryHub()
    bus = await started(hub)
    got: list[Tick] = []
    bus.subscribe(bus.keys.clock_tick(0), Tick, got.append)
    bad = Tick.model_construct(step=-3, phase=0, t=0.0, dt=1.0, mode="sim")  # bypasses validation
    bus.publish(bus.keys.clock_tick(0), bad)
    await hub.settle()
    (p,) = bus.published
    assert p.error is not None and "step" in p.error
    assert got == [] and bus.stats.rejected == 1
    await bus.close()


async def test_latest_keeps_only_the_newest_while_the_handler_is_busy_and_fifo_drops_beyond_maxsize():
    hub = MemoryHub()
    bus = await started(hub)
    k = bus.keys
    gate = asyncio.Event()
    latest: list[str] = []
    fifo: list[str] = []

    async def busy(msg: Expression) -> None:
        latest.append(msg.name)
        await gate.wait()

    bus.subscribe(k.expression(), Expression, busy, policy=Policy.LATEST)
    bus.subscribe(k.decision(), Expression, lambda m: fifo.append(m.name), policy="fifo", maxsize=2)
    hub.publish(k.expression(), expression("first"))
    for _ in range(3):
        await asyncio.sleep(0)  # the handler of "first" is now waiting on the gate
    assert latest == ["first"]
    for name in ("x", "y", "newest"):
        hub.publish(k.expression(), expression(name))
    for name in ("f1", "f2", "f3", "f4"):
        hub.publish(k.decision(), expression(name))
    for _ in range(3):
        await asyncio.sleep(0)
    gate.set()
    await hub.settle()
    assert latest == ["first", "newest"]
    assert fifo == ["f1", "f2"]
    assert bus.stats.dropped == 2 + 2
    await bus.close()


async def test_with_key_gives_the_handler_the_concrete_key_of_a_wildcard():
    hub = MemoryHub()
    bus = await started(hub)
    k = bus.keys
    got: list[tuple[str, str]] = []
    bus.subscribe(k.action_status("*"), ActionStatus, lambda m, key: got.append((key, m.action)), with_key=True)
    hub.publish(k.action_status("eat"), ActionStatus(action="eat", state="idle"))
    hub.publish(k.action_status("play"), ActionStatus(action="play", state="idle"))
    await hub.settle()
    assert got == [(k.action_status("eat"), "eat"), (k.action_status("play"), "play")]
    await bus.close()


async def test_a_failing_handler_is_counted_and_the_next_message_is_handled():
    hub = MemoryHub()
    bus = await started(hub)
    got: list[str] = []

    def handler(msg: Expression) -> None:
        if msg.name == "bad":
            raise ValueError("boom")
        got.append(msg.name)

    bus.subscribe(bus.keys.expression(), Expression, handler)
    for name in ("good", "bad", "after"):
        hub.publish(bus.keys.expression(), expression(name))
    await hub.settle()
    assert got == ["good", "after"] and bus.stats.errors == 1
    await bus.close()


async def test_settle_fails_saying_which_bus_is_busy_when_a_handler_does_not_return():
    async with MemoryHub() as hub:
        bus = await started(hub, "stuck")
        gate = asyncio.Event()

        async def hang(msg: Expression) -> None:
            await gate.wait()

        bus.subscribe(bus.keys.expression(), Expression, hang)
        hub.publish(bus.keys.expression(), expression("x"))
        with pytest.raises(AssertionError, match=r"busy after 0.05s \(buses: \['stuck'\]"):
            await hub.settle(timeout=0.05)
        gate.set()
        await hub.settle()


async def test_wants_says_whether_anyone_listens_and_a_closed_subscription_hears_nothing_more():
    hub = MemoryHub()
    bus = await started(hub)
    k = bus.keys
    assert not bus.wants(k.health("svc"))  # a heartbeat nobody hears is not built
    got: list[str] = []
    sub = bus.subscribe(k.health("*"), Expression, lambda m: got.append(m.name), stream=True)  # ordered here
    assert bus.wants(k.health("svc"))
    hub.publish(k.health("svc"), expression("one"))
    await hub.settle()
    sub.close()
    hub.publish(k.health("svc"), expression("two"))
    await hub.settle()
    assert got == ["one"] and not bus.wants(k.health("svc"))
    await bus.close()


async def test_tokens_queries_and_liveliness_work_between_the_buses_of_a_hub():
    hub = MemoryHub()
    spec = RobotSpec.load("config/robot.yaml")
    service = build_service(HomeostasisService, spec)
    probe = await started(hub, "probe")
    events: list[tuple[str, bool]] = []
    probe.subscribe_liveliness(probe.keys.alive("*"), lambda key, alive: events.append((key, alive)))
    await service.start(hub.bus(service.name))
    await hub.settle()
    assert await probe.alive(probe.keys.alive("*")) == [probe.keys.alive("homeostasis")]
    ((key, health),) = await probe.query(probe.keys.health("homeostasis"), Health)
    assert key == probe.keys.health("homeostasis") and health.service == "homeostasis" and health.state == "running"
    await service.stop()
    await hub.settle()
    assert events == [(probe.keys.alive("homeostasis"), True), (probe.keys.alive("homeostasis"), False)]
    assert await probe.alive(probe.keys.alive("*")) == []
    assert await probe.query(probe.keys.health("homeostasis"), Health) == []
    await probe.close()


async def test_homeostasis_on_the_memory_bus_drifts_then_applies_the_running_action():
    spec = RobotSpec.load("config/robot.yaml")
    service = build_service(HomeostasisService, spec)
    async with MemoryHub(spec.runtime.robot_id, spec.vocabulary) as hub:
        bus = await hub.start(service)
        k = hub.keys
        hub.tick(0, service.phase)
        await hub.settle()
        hub.publish(k.action_status("eat"), ActionStatus(action="eat", state="running", effect={"hunger": 10.0}))
        hub.tick(1, service.phase)
        await hub.settle()
    states = hub.of(k.homeostasis_state(), HomeostasisState)
    assert [s.step for s in states] == [0, 1]
    # step 0: every deficit starts at 50 and drifts by its rate (fatigue 0.2, hunger/thirst 0.5, boredom 0.3)
    assert states[0].deficits == pytest.approx({"fatigue": 50.2, "hunger": 50.5, "thirst": 50.5, "boredom": 50.3})
    assert states[0].action is None and states[0].reductions == {}
    # step 1: eating replaces hunger's drift by its effect
    assert states[1].deficits == pytest.approx({"fatigue": 50.4, "hunger": 40.5, "thirst": 51.0, "boredom": 50.6})
    assert states[1].action == "eat" and states[1].reductions == {"hunger": 10.0}
    acks = [(p.msg.step, p.msg.service) for p in bus.published if p.key == k.clock_ack("homeostasis")]
    assert acks == [(0, "homeostasis"), (1, "homeostasis")]
    assert hub.tokens == {}  # stopped when the hub closed


async def test_perception_on_the_memory_bus_turns_a_dark_reading_into_an_onset():
    from minibus.bus.schemas import LightReading, Perception, Stimulus

    spec = RobotSpec.load("config/robot.yaml")
    service = build_service(PerceptionService, spec)
    async with MemoryHub(spec.runtime.robot_id, spec.vocabulary) as hub:
        await hub.start(service)
        k = hub.keys
        hub.publish(k.sensor("photosensor"), LightReading(level=0.9))
        hub.tick(0, service.phase)
        await hub.settle()
        hub.publish(k.sensor("photosensor"), LightReading(level=0.05))
        hub.tick(1, service.phase)
        await hub.settle()
    onsets = [(s.name, s.present, s.step) for s in hub.of(k.stimulus("*"), Stimulus) if s.source == "perception"]
    assert onsets == [("lights_off", True, 1)]
    frames = hub.of(k.perception(), Perception)
    assert [f.present.get("lights_off") for f in frames] == [False, True]
