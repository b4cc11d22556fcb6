"""The bus over real Zenoh sessions: two clients of an embedded loopback router."""

import asyncio

from structlog.testing import capture_logs

from minibus.bus.schemas import Decision, Expression, HomeostasisState, Stimulus, Vocabulary
from minibus.testing import Recorder, alive_keys, sync, wait_until

VOCAB = Vocabulary(stimuli=frozenset({"broccoli", "water"}), processes=frozenset({"hunger"}))


async def test_typed_round_trip_between_two_clients(router):
    sender, receiver = await router.bus(), await router.bus()
    rec = await Recorder(receiver, receiver.keys.stimulus("*"), Stimulus).start()
    sender.publish(sender.keys.stimulus("broccoli"), Stimulus(name="broccoli", present=True, step=3))
    sender.publish(sender.keys.stimulus("water"), Stimulus(name="water", present=False, step=4))
    items = await rec.wait_for(2)
    assert items == [
        ("mini/mini/stimulus/broccoli", Stimulus(name="broccoli", present=True, step=3)),
        ("mini/mini/stimulus/water", Stimulus(name="water", present=False, step=4)),
    ]
    assert sender.stats.msgs_out == 2
    assert receiver.stats.msgs_in == 2 and receiver.stats.rejected == 0


async def test_other_robots_keys_are_not_delivered(router):
    mini, other = await router.bus(), await router.bus(robot_id="other")
    rec = await Recorder(mini, mini.keys.all(), Stimulus).start()
    other.publish(other.keys.stimulus("water"), Stimulus(name="water", present=True))
    mini.publish(mini.keys.stimulus("broccoli"), Stimulus(name="broccoli", present=True))
    await rec.wait_for(1)
    await asyncio.sleep(0.05)  # the other robot's does not come: an absence is waited for with time
    assert [key for key, _ in rec.items] == ["mini/mini/stimulus/broccoli"]


async def test_invalid_payloads_are_rejected_counted_and_logged(router):
    sender, receiver = await router.bus(), await router.bus(vocabulary=VOCAB)
    key = receiver.keys.homeostasis_state()
    rec = await Recorder(receiver, key, HomeostasisState).start()
    good = HomeostasisState(step=1, t=1.0, deficits={"hunger": 10.0}, wellbeing=90.0)
    bad = {
        "not json": b"{not json",
        "wrong schema": b'{"step": 1, "t": 1.0, "colour": "red"}',
        "out of range": good.model_dump_json().replace("10.0", "250.0"),
        "unknown name": good.model_dump_json().replace("hunger", "loneliness"),
        "nan": good.model_dump_json().replace("10.0", "NaN"),
    }
    reasons = []
    for payload in bad.values():  # one at a time, each followed by a good message
        with capture_logs() as logs:
            sender.publish_raw(key, payload)
            sender.publish(key, good)  # same link, so it arrives after the bad one
            await rec.wait_for(len(rec) + 1)
        rejected = [e for e in logs if e["event"] == "payload_rejected"]
        assert len(rejected) <= 1
        reasons += [e["reason"] for e in rejected]
        assert all(
            e["key"] == key and e["model"] == "HomeostasisState" and e["log_level"] == "warning" for e in rejected
        )
    assert rec.messages == [good] * len(bad)
    assert receiver.stats.rejected == len(bad)
    assert receiver.stats.msgs_in == len(bad)
    # the 1st, 2nd and 4th rejects on a key are logged (then the 8th, 16th, ...)
    assert len(reasons) == 3
    assert "json" in reasons[0].lower()
    assert reasons[1].startswith("deficits: Field required")
    assert "unknown process 'loneliness'" in reasons[2]


async def test_out_of_range_and_nan_give_reasons_and_a_flood_is_logged_sparsely(router):
    sender, receiver = await router.bus(), await router.bus(vocabulary=VOCAB)
    good = HomeostasisState(step=1, t=1.0, deficits={"hunger": 10.0}, wellbeing=90.0)
    k1, k2 = receiver.keys.homeostasis_state(), receiver.keys.motivation()
    rec = await Recorder(receiver, k1, HomeostasisState).start()
    receiver.subscribe(k2, HomeostasisState, lambda m: None)
    await sync(receiver)  # the router knows the new subscription before anything is sent
    with capture_logs() as logs:
        sender.publish_raw(k1, good.model_dump_json().replace("10.0", "250.0"))
        sender.publish_raw(k2, good.model_dump_json().replace("10.0", "NaN"))
        for _ in range(98):
            sender.publish_raw(k1, b"garbage")
        sender.publish(k1, good)
        await rec.wait_for(1)
    rejected = [e for e in logs if e["event"] == "payload_rejected"]
    assert receiver.stats.rejected == 100
    first = {e["key"]: e["reason"] for e in rejected if e["count"] == 1}
    assert first[k1].startswith("deficits.hunger:") and "100" in first[k1]
    assert first[k2].startswith("deficits.hunger:") and "finite" in first[k2]
    assert sorted(e["count"] for e in rejected if e["key"] == k1) == [1, 2, 4, 8, 16, 32, 64]


async def test_a_failing_handler_is_counted_and_delivery_goes_on(router):
    sender, receiver = await router.bus(), await router.bus()
    seen = []

    def sync_handler(msg):
        seen.append(("sync", msg.name))
        if msg.name == "boom":
            raise RuntimeError("handler bug")

    async def async_handler(msg):
        await asyncio.sleep(0)  # a handler that awaits
        seen.append(("async", msg.name))
        if msg.name == "boom":
            raise ValueError("async handler bug")

    key = receiver.keys.expression()
    receiver.subscribe(key, Expression, sync_handler)
    receiver.subscribe(key, Expression, async_handler)
    rec = await Recorder(receiver, key, Expression).start()
    with capture_logs() as logs:
        for name in ("ok", "boom", "after"):
            sender.publish(key, Expression(name=name, source="test"))
        await rec.wait_for(3)
        # the other handlers of the last message may still be queued
        await wait_until(lambda: len(seen) >= 6, 5, "every handler of the three", seen=lambda: seen)
    assert sorted(seen) == sorted([(kind, n) for kind in ("sync", "async") for n in ("ok", "boom", "after")])
    assert receiver.stats.errors == 2
    failed = [e for e in logs if e["event"] == "handler_failed"]
    assert len(failed) == 2 and all(e["key"] == key for e in failed)


async def test_liveliness_token_appears_and_disappears(router):
    owner, watcher = await router.bus(), await router.bus()
    events = []
    changed = asyncio.Event()

    def on_alive(key, alive):
        events.append((key, alive))
        changed.set()

    watcher.subscribe_liveliness(watcher.keys.alive("*"), on_alive)
    await sync(watcher)
    token = owner.declare_token(owner.keys.alive("probe"))
    await asyncio.wait_for(changed.wait(), 2.0)
    assert events == [("mini/mini/alive/probe", True)]
    assert await alive_keys(watcher, ["mini/mini/alive/probe"]) == ["mini/mini/alive/probe"]

    changed.clear()
    token.undeclare()
    await asyncio.wait_for(changed.wait(), 2.0)
    assert events[-1] == ("mini/mini/alive/probe", False)
    assert await alive_keys(watcher, []) == []


async def test_liveliness_history_reports_tokens_already_there(router):
    owner, watcher = await router.bus(), await router.bus()
    owner.declare_token(owner.keys.alive("early"))
    await sync(owner)
    events = []
    watcher.subscribe_liveliness(watcher.keys.alive("*"), lambda key, alive: events.append((key, alive)))
    await wait_until(lambda: events, 5, "the token declared before the subscription")
    assert events == [("mini/mini/alive/early", True)]


async def test_closing_a_bus_withdraws_its_token(router):
    owner, watcher = await router.bus(), await router.bus()
    owner.declare_token(owner.keys.alive("leaving"))
    await sync(owner)
    assert await alive_keys(watcher, ["mini/mini/alive/leaving"]) == ["mini/mini/alive/leaving"]
    await owner.close()
    assert await alive_keys(watcher, []) == []


async def test_query_round_trip(router):
    server, client = await router.bus(), await router.bus()
    calls = []

    def reply():
        calls.append(1)
        return Expression(name="pong", source="server")

    server.declare_queryable(server.keys.health("server"), reply)
    await sync(server)
    replies = await client.query(client.keys.health("*"), Expression, timeout=1.0)
    assert replies == [("mini/mini/health/server", Expression(name="pong", source="server"))]
    assert calls == [1]


async def test_query_without_a_reply_returns_nothing_quickly(router):
    server, client = await router.bus(), await router.bus()
    server.declare_queryable(server.keys.health("silent"), lambda: None)
    await sync(server)
    loop = asyncio.get_running_loop()
    start = loop.time()
    assert await client.query(client.keys.health("silent"), Expression, timeout=2.0) == []
    assert loop.time() - start < 1.5  # dropped queries finish at once, not at the timeout


async def test_invalid_query_replies_are_rejected(router):
    server, client = await router.bus(), await router.bus()
    server.declare_queryable(server.keys.health("server"), lambda: Expression(name="pong", source="server"))
    await sync(server)
    replies = await client.query(client.keys.health("server"), Stimulus, timeout=1.0)
    assert replies == [] and client.stats.rejected == 1


async def test_an_oversized_query_reply_is_refused_undecoded_by_a_tool(router):
    from minibus.bus.session import MAX_REPLY

    raw, client = router.session(), await router.bus()
    assert client.max_payload is None  # a tool's bus: no trust settings
    big = b'{"name": "pong", "source": "server", "pad": "' + b"x" * MAX_REPLY + b'"}'
    queryable = raw.declare_queryable("mini/mini/health/big", lambda q: q.reply("mini/mini/health/big", big))
    try:

        async def refused() -> bool:  # asked again until the queryable is routed (no reply, no reject)
            replies = await client.query(client.keys.health("*"), Expression, timeout=2.0)
            assert replies == []
            return client.stats.rejected > 0

        await wait_until(refused, 10, "the big reply refused")
        assert client.stats.rejected == 1
        assert "cap" in client.last_reason  # refused for its size, before any decoding
    finally:
        queryable.undeclare()


async def test_subscribe_before_start_is_an_error(router):
    from minibus.bus import Bus

    bus = Bus(router.session(), "mini")
    try:
        bus.subscribe(bus.keys.perception(), Stimulus, lambda m: None)
    except RuntimeError as exc:
        assert "start()" in str(exc)
    else:
        raise AssertionError("subscribe before start() did not raise")


async def test_a_garbage_flood_never_pushes_a_valid_message_out_of_a_full_queue(router):
    sender, receiver = await router.bus(), await router.bus(vocabulary=VOCAB)
    key = receiver.keys.decision()
    got = []
    gate = asyncio.Event()

    async def slow(msg):  # the consumer is busy while the flood arrives
        await gate.wait()
        got.append(msg)

    receiver.subscribe(key, Decision, slow, maxsize=4)
    await sync(receiver)
    valid = [Decision(step=i, t=float(i), action=None) for i in range(4)]
    sender.publish(key, valid[0])
    for _ in range(200):
        sender.publish_raw(key, b"garbage")
    for msg in valid[1:]:
        sender.publish(key, msg)
    await sync(sender)
    await wait_until(lambda: receiver.stats.rejected >= 200, 3, "200 rejects", seen=lambda: receiver.stats.rejected)
    gate.set()
    await wait_until(lambda: len(got) >= 4, 3, "the 4 valid messages", seen=lambda: got)
    assert got == valid  # a FIFO queue of 4 kept all four valid messages
    assert receiver.stats.rejected == 200 and receiver.stats.dropped == 0


async def test_a_flood_of_failing_messages_is_counted_but_its_tracebacks_are_thinned_out(router):
    """A handler failing on every message of a flood logged a traceback each (0.3 s apiece
    with the console renderer: the loop never caught up). Every failure is counted; the
    traceback is logged on the 1st, 2nd, 4th, ... failure on a key."""
    sender, receiver = await router.bus(), await router.bus()
    key = receiver.keys.expression()

    def broken(msg):
        raise ValueError("handler bug")

    receiver.subscribe(key, Expression, broken)
    rec = await Recorder(receiver, key, Expression).start()
    with capture_logs() as logs:
        for i in range(100):
            sender.publish(key, Expression(name=f"x{i}", source="test"))
        await rec.wait_for(100)
        await wait_until(lambda: receiver.stats.errors == 100, 5, "every failure counted")
    failed = [e for e in logs if e["event"] == "handler_failed"]
    assert [e["count"] for e in failed] == [1, 2, 4, 8, 16, 32, 64]


async def test_failing_messages_on_invented_keys_are_thinned_out_by_subscription(router):
    """Under a wildcard the sender picks the keys: the thinning counts per subscription."""
    sender, receiver = await router.bus(), await router.bus()

    def broken(msg, key):
        raise ValueError("handler bug")

    pattern = f"{receiver.keys.prefix}/expression/*"
    receiver.subscribe(pattern, Expression, broken, with_key=True)
    with capture_logs() as logs:
        for i in range(100):
            sender.publish(f"{receiver.keys.prefix}/expression/k{i}", Expression(name="x", source="test"))
        await wait_until(lambda: receiver.stats.errors == 100, 5, "every failure counted")
    failed = [e for e in logs if e["event"] == "handler_failed"]
    assert [e["count"] for e in failed] == [1, 2, 4, 8, 16, 32, 64]
