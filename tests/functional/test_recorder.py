"""The recorder, the replay input service and `minibus play` over real in-process Zenoh
sessions on a loopback router."""

from __future__ import annotations

import asyncio
import json

from minibus.bus.schemas import Decision, Dopamine, Feedback, Health, LightReading, Stimulus, Tick
from minibus.cli.main import main
from minibus.record.recorder import BusRecorder
from minibus.record.recording import RecordingWriter, RunInfo, open_recording, selector
from minibus.testing import Recorder, ServiceHarness, sync, wait_until


def _tick(step: int, phase: int = 0) -> Tick:
    return Tick(step=step, phase=phase, t=float(step), dt=1.0, mode="sim")


async def test_the_recorder_writes_every_key_of_its_robot_with_step_and_times(router, tmp_path):
    bus, other = await router.bus(), await router.bus(robot_id="other")
    k = bus.keys
    path = tmp_path / "bus.mcap"
    writer = RecordingWriter(path, RunInfo(robot_id="mini"), config={"robot_id": "mini"})
    rec = BusRecorder(router.session(), writer, "mini", selector("mini"))
    await asyncio.to_thread(rec.start)
    for step in range(3):
        bus.publish(k.clock_tick(0), _tick(step))
        bus.publish(
            k.dopamine("eat"), Dopamine(action="eat", step=step, t=step, dopamine=0.1 * step, expected_reward=0.0)
        )
        bus.publish(k.health("arbiter"), Health(service="arbiter", pid=1, host="h", started_at=0, uptime=1))
        other.publish(other.keys.decision(), Decision(step=step, t=step, action=None))
    bus.publish_raw(k.decision(), b"not json at all")  # recorded as it came: the recorder never decodes
    probe = await Recorder(bus, k.dopamine("*"), Dopamine).start()
    bus.publish(k.dopamine("eat"), Dopamine(action="eat", step=3, t=3, dopamine=0.0, expected_reward=0.0))
    await probe.wait_for(1)
    # the recorder's reader takes them in order: the last one written means every one was seen
    await wait_until(
        lambda: rec.writer.messages >= 8, 10, "the 8 kept messages written", seen=lambda: rec.writer.messages
    )
    await asyncio.to_thread(rec.stop)
    got = list(open_recording(path).messages())
    assert [m.key.split("/", 2)[2] for m in got] == ["clock/tick/0", "dopamine/eat"] * 3 + ["decision", "dopamine/eat"]
    assert [m.step for m in got] == [0, 0, 1, 1, 2, 2, 2, 2]
    assert [m.schema for m in got[:2]] == ["Tick", "Dopamine"]
    assert got[-2].data == b"not json at all"
    assert all(m.publish_ns > 0 and abs(m.publish_ns - m.log_ns) < 5e9 for m in got)  # the router's timestamp
    assert [m.log_ns for m in got] == sorted(m.log_ns for m in got)


async def test_the_recorder_keeps_the_order_of_a_burst_across_keys_and_stop_ends_its_reader(router, tmp_path):
    """The recorder's subscriber is a stream (a Zenoh channel and a reader thread): one
    subscriber, so a burst across keys keeps its order (every message's step is right);
    stop() undeclares it, records what had arrived and ends the reader thread."""
    import threading

    bus = await router.bus()
    k = bus.keys
    path = tmp_path / "burst.mcap"
    writer = RecordingWriter(path, RunInfo(robot_id="mini"), config={"robot_id": "mini"})
    rec = BusRecorder(router.session(), writer, "mini", selector("mini"))
    await asyncio.to_thread(rec.start)
    assert [t.name for t in threading.enumerate()].count("recorder-reader") == 1
    steps = 300
    for step in range(steps):  # 2,400 messages as fast as the bus sends them
        bus.publish(k.clock_tick(0), _tick(step))
        for action in ("eat", "drink", "play", "sleep", "walk", "rest", "look"):
            bus.publish(
                k.dopamine(action), Dopamine(action=action, step=step, t=step, dopamine=0.0, expected_reward=0.0)
            )
    probe = await Recorder(bus, k.decision(), Decision).start()
    bus.publish(k.decision(), Decision(step=steps, t=steps, action=None))
    await probe.wait_for(1, timeout=10)
    await wait_until(
        lambda: rec.writer.messages + len(rec._queue) + rec.dropped >= steps * 8 + 1,
        10,
        "the burst taken by the recorder's reader",
        seen=lambda: (rec.writer.messages, rec.dropped),
    )
    await asyncio.to_thread(rec.stop)
    assert "recorder-reader" not in [t.name for t in threading.enumerate()]
    got = [m for m in open_recording(path).messages() if "/dopamine/" in m.key]
    assert len(got) == steps * 7 and rec.dropped == 0
    assert [json.loads(m.data)["step"] for m in got] == [m.step for m in got]  # each after its own tick
    assert [m.step for m in got] == sorted(m.step for m in got)


async def test_the_recorder_is_bounded_in_bytes_and_refuses_payloads_over_the_robots_cap(router, tmp_path):
    """A flood of big payloads cannot grow the recorder's memory: a payload over the
    robot's ``trust.max_payload`` is counted and never copied, what waits for the writer
    is bounded in bytes too, and samples outside the selection take no room at all."""
    bus = await router.bus()
    k = bus.keys
    path = tmp_path / "bounded.mcap"
    writer = RecordingWriter(path, RunInfo(robot_id="mini"), config={"robot_id": "mini"})
    rec = BusRecorder(router.session(), writer, "mini", selector("mini"), max_payload=1000, max_bytes=3200)
    rec.batch_every = 30.0  # the writer waits: everything stays queued until stop()
    await asyncio.to_thread(rec.start)
    bus.publish_raw(k.decision(), b"x" * 2000)  # over the cap
    for _ in range(50):  # not selected (health is left out by default): no room taken, not dropped
        bus.publish_raw(k.health("arbiter"), b"h" * 900)
    for i in range(10):  # 10 x 500 bytes against 3200: 6 wait, 4 are dropped (the small tick still fits)
        bus.publish_raw(k.decision(), bytes([65 + i]) * 500)
    probe = await Recorder(bus, k.clock_tick(0), Tick).start()
    bus.publish(k.clock_tick(0), _tick(1))  # a tick: recorded (it carries the step), after the rest
    await probe.wait_for(1)
    await wait_until(
        lambda: len(rec._queue) >= 7,
        10,
        "the tick queued behind the 6 that fit",
        seen=lambda: (len(rec._queue), rec.dropped),
    )
    assert rec.oversize == 1 and rec.dropped == 1 + 4, (rec.oversize, rec.dropped)
    await asyncio.to_thread(rec.stop)
    got = [m.data for m in open_recording(path).messages()]
    assert got[:6] == [bytes([65 + i]) * 500 for i in range(6)] and len(got) == 7  # and the tick
    assert open_recording(path).metadata["minibus.end"]["dropped"] == "5"  # said in the file too


async def test_the_replay_service_publishes_a_steps_inputs_on_its_tick(router, tmp_path):
    from services.replay.service import ReplayInputs

    path = tmp_path / "inputs.mcap"
    w = RecordingWriter(path, RunInfo(robot_id="mini"), config={"robot_id": "mini"})
    rows = [
        ("clock/tick/0", _tick(0)),
        ("sensor/photosensor", LightReading(level=0.2)),
        ("clock/tick/2", _tick(0, 2)),
        ("stimulus/water", Stimulus(name="water", present=True, source="cli")),
        ("clock/tick/0", _tick(1)),
        ("sensor/photosensor", LightReading(level=0.9)),
        ("clock/tick/4", _tick(1, 4)),
        ("feedback", Feedback(gesture="hit", reward=-1.0)),
    ]
    step = 0
    for i, (rel, msg) in enumerate(rows):
        if rel.startswith("clock/tick"):
            step = msg.step
        w.write(f"mini/mini/{rel}", msg.model_dump_json().encode(), i + 1, None, step)
    w.close()
    async with ServiceHarness(router) as h:
        light = await h.record(h.keys.sensor("photosensor"), LightReading)
        stim = await h.record(h.keys.stimulus("*"), Stimulus)
        fb = await h.record(h.keys.feedback(), Feedback)
        await h.start(h.service(ReplayInputs, "replay_inputs", {"file": str(path)}))
        h.tick(Tick(step=0, phase=1, t=0.0, dt=1.0, mode="sim"))
        await light.wait_for(1)
        await sync(h.probe)
        assert len(stim) == 0 and len(fb) == 0  # injected after PERCEIVE of step 0: perceived in step 1
        h.tick(Tick(step=1, phase=1, t=1.0, dt=1.0, mode="sim"))
        await light.wait_for(2)
        await stim.wait_for(1)
        await sync(h.probe)
        assert len(fb) == 0  # injected after VALUE of step 1: counted in step 2
        h.tick(Tick(step=2, phase=1, t=2.0, dt=1.0, mode="sim"))
        await fb.wait_for(1)
        assert [m.level for m in light.messages] == [0.2, 0.9]
        assert stim.messages[0].name == "water"
        assert fb.messages == [Feedback(gesture="hit", reward=-1.0)]


async def test_play_republishes_a_window_of_steps_in_order_without_the_clock(router, tmp_path):
    path = tmp_path / "play.mcap"
    w = RecordingWriter(path, RunInfo(robot_id="mini"), config={"robot_id": "mini"})
    for step in range(10):
        w.write("mini/mini/clock/tick/0", _tick(step).model_dump_json().encode(), step * 10_000_000 + 1, None, step)
        w.write(
            "mini/mini/decision",
            Decision(step=step, t=step, action=None).model_dump_json().encode(),
            step * 10_000_000 + 2,
            None,
            step,
        )
    w.close()
    bus = await router.bus()
    decisions = await Recorder(bus, bus.keys.decision(), Decision).start()
    ticks = await Recorder(bus, bus.keys.clock_tick(), Tick).start()
    code = await asyncio.to_thread(
        main, ["play", str(path), "--start", "3", "--end", "6", "--rate", "10", "--connect", router.endpoint]
    )
    assert code == 0
    await decisions.wait_for(4)
    assert [m.step for m in decisions.messages] == [3, 4, 5, 6]
    assert len(ticks) == 0
    decisions.clear()
    code = await asyncio.to_thread(
        main, ["play", str(path), "--start", "0.025s", "--end", "0.045s", "--connect", router.endpoint]
    )  # by time into the recording
    assert code == 0
    await decisions.wait_for(2)
    assert [m.step for m in decisions.messages] == [3, 4]
    code = await asyncio.to_thread(main, ["play", str(path), "--rate", "0", "--clock", "--connect", router.endpoint])
    await ticks.wait_for(10)
    assert [m.step for m in ticks.messages] == list(range(10))
    assert json.loads(open_recording(path).metadata["minibus"]["robot_id"]) == "mini"
