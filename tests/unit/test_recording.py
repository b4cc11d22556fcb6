"""The recording format (minibus.record.recording) and the replay's pure logic (minibus.record.replay):
keys to models, writing and reading MCAP, incomplete and foreign files, bounded memory,
the inputs of a step and the comparison of two runs."""

from __future__ import annotations

import inspect
import json
import tracemalloc

import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from minibus.bus import schemas as s
from minibus.bus.keys import HELPERS, MESSAGES, Keys
from minibus.config.devices import sensor_models
from minibus.errors import UserError
from minibus.observe.catalog import catalog_of, framework
from minibus.observe.topics import TOPICS
from minibus.record.recording import Recorded, RecordingWriter, RunInfo, open_recording, selector, summarize
from minibus.record.replay import Outputs, compare, plan_inputs, replay_config

K = Keys("mini")
NOT_MESSAGES = {*HELPERS, "alive"}  # helpers (a wildcard, a service's own key), liveliness tokens
CATALOG = framework("mini")
model_for = CATALOG.model_for


def test_every_key_of_the_keys_module_has_its_model():
    assert set(MESSAGES) | set(HELPERS) == {
        n for n, _ in inspect.getmembers(Keys, inspect.isfunction) if not n.startswith("_")
    }
    for name, method in inspect.getmembers(Keys, inspect.isfunction):
        if name.startswith("_") or name in NOT_MESSAGES:
            continue
        args = ["x"] * (len(inspect.signature(method).parameters) - 1)
        if name in ("sensor", "mock"):
            for kind, model in sensor_models().items():
                assert model_for(getattr(K, name)(kind)) is model
            continue
        key = getattr(K, name)(*args) if name != "clock_tick" else K.clock_tick(3)
        assert model_for(key) is not None, f"Keys.{name} ({key}) has no model in keys.MESSAGES"
    for topic, (key, model, _) in TOPICS.items():  # the CLI's names agree with the catalog
        assert model_for(key(K).replace("*", "x")) is model, topic
    assert model_for(K.alive("x")) is None and model_for("mini/mini/nothing/here") is None
    assert len(CATALOG) >= 17


def test_the_catalog_of_a_config_has_its_device_kinds_and_the_recorder_uses_it(tmp_path):
    raw = {"robot_id": "r2", "devices": {"thermal": {"sense": "presence"}}}
    cat = catalog_of(raw)
    assert cat.model_for("mini/r2/sensor/thermal") is s.CameraReading
    assert cat.model_for("mini/r2/mock/thermal") is s.CameraReading
    assert cat.model_for("mini/mini/decision") is None  # another robot's key
    w = RecordingWriter(tmp_path / "a.mcap", RunInfo(robot_id="r2"), config=raw)
    w.write("mini/r2/sensor/thermal", s.CameraReading(user_present=True).model_dump_json().encode(), 1)
    w.write("mini/r2/unknown/key", b"{}", 2)
    w.close()
    with open(tmp_path / "a.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    names = {c.topic: summary.schemas[c.schema_id].name if c.schema_id else "" for c in summary.channels.values()}
    assert names == {"mini/r2/sensor/thermal": "CameraReading", "mini/r2/unknown/key": ""}


def _tick(step: int, phase: int) -> bytes:
    return s.Tick(step=step, phase=phase, t=float(step), dt=1.0, mode="sim").model_dump_json().encode()


def _write(path, messages, **kw) -> RecordingWriter:
    w = RecordingWriter(path, RunInfo(robot_id="mini", mode="sim", seed=4), config={"robot_id": "mini"}, **kw)
    for i, (key, msg, step) in enumerate(messages):
        data = msg if isinstance(msg, bytes) else msg.model_dump_json().encode()
        w.write(key, data, 1_000_000_000 + i * 1000, 2_000_000_000 + i, step)
    return w


def test_a_closed_recording_has_json_schema_channels_and_its_index(tmp_path):
    path = tmp_path / "a.mcap"
    dop = s.Dopamine(action="eat", step=1, t=1.0, dopamine=0.5, expected_reward=0.25)
    w = _write(
        path,
        [
            (K.clock_tick(0), _tick(1, 0), 1),
            (K.dopamine("eat"), dop, 1),
            (K.decision(), s.Decision(step=1, t=1.0, action="eat"), 1),
        ],
    )
    w.close()
    with open(path, "rb") as f:  # the mcap library's own reader: summary, statistics, schemas
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == 3 and summary.chunk_indexes
        by_topic = {c.topic: c for c in summary.channels.values()}
        chan = by_topic[K.dopamine("eat")]
        assert chan.message_encoding == "json"
        schema = summary.schemas[chan.schema_id]
        assert schema.encoding == "jsonschema" and schema.name == "Dopamine"
        assert "expected_reward" in json.loads(schema.data)["properties"]
        msgs = [(c.topic, m.log_time, m.publish_time, m.sequence, m.data) for _, c, m in reader.iter_messages()]
    assert msgs[1] == (K.dopamine("eat"), 1_000_001_000, 2_000_000_001, 1, dop.model_dump_json().encode())
    rec = open_recording(path)
    assert rec.complete and rec.info.seed == 4 and rec.info.mode == "sim" and rec.config() == {"robot_id": "mini"}
    assert [m.key for m in rec.messages()] == [K.clock_tick(0), K.dopamine("eat"), K.decision()]
    info = summarize(rec)
    assert info["messages"] == 3 and info["steps"] == 1
    assert {t["key"]: t["schema"] for t in info["topics"]}[K.decision()] == "Decision"


def test_a_cut_recording_is_refused_unless_recovered_and_its_complete_chunks_read(tmp_path):
    path = tmp_path / "cut.mcap"
    w = _write(path, [])
    for i in range(300):
        w.write(K.decision(), s.Decision(step=i, t=float(i), action=None).model_dump_json().encode(), 10 + i, None, i)
        if i in (99, 199):
            w._writer.flush()  # what the periodic flush does: closes the chunk
    size_two_chunks = w.size()
    w.close()
    data = path.read_bytes()
    cut = tmp_path / "killed.mcap"
    cut.write_bytes(data[: size_two_chunks + 50])  # as after kill -9: two chunks and the start of a third
    with pytest.raises(UserError, match="incomplete"):
        open_recording(cut)
    rec = open_recording(cut, recover=True)
    steps = [json.loads(m.data)["step"] for m in rec.messages()]
    assert steps == list(range(200)) and rec.truncated
    (tmp_path / "foreign.mcap").write_bytes(b"PK\x03\x04 not an mcap at all" * 10)
    with pytest.raises(UserError, match="not an MCAP file"):
        open_recording(tmp_path / "foreign.mcap")
    with open(tmp_path / "other.mcap", "wb") as f:  # a valid MCAP file of somebody else
        other = Writer(f)
        other.start()
        other.finish()
    with pytest.raises(UserError, match="not a Minibus recording"):
        open_recording(tmp_path / "other.mcap")
    (tmp_path / "header.mcap").write_bytes(data[:20])
    with pytest.raises(UserError):
        open_recording(tmp_path / "header.mcap", recover=True)


def test_memory_stays_bounded_whatever_the_length(tmp_path):
    def peak(n: int) -> int:
        payload = s.Decision(step=1, t=1.0, action="eat", reason="x" * 100).model_dump_json().encode()
        tracemalloc.start()
        w = RecordingWriter(tmp_path / f"{n}.mcap", RunInfo(robot_id="mini"), chunk_size=64 * 1024, flush_every=1e9)
        for i in range(n):
            w.write(K.decision(), payload, i, None, i)
        w.close()
        _, top = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        return top

    small, large = peak(3000), peak(30000)
    assert large < 1.5 * small + 256 * 1024, (small, large)  # 10x the messages, not 10x the memory


def test_selector_leaves_out_health_by_default_and_follows_topics_and_exclude():
    keep = selector("mini")
    assert keep(K.decision()) and keep(K.dopamine("eat")) and not keep(K.health("arbiter"))
    assert not keep("mini/other/decision")
    assert selector("mini", health=True)(K.health("arbiter"))
    some = selector("mini", topics=["dopamine/*", "decision"], exclude=["dopamine/play"])
    assert some(K.dopamine("eat")) and some(K.decision()) and not some(K.dopamine("play"))
    assert not some(K.motivation())
    assert selector("mini", topics=["action"])(K.action_status("eat"))  # a family and what is under it


def _rec(key: str, msg) -> Recorded:
    return Recorded(key, msg if isinstance(msg, bytes) else msg.model_dump_json().encode(), 0, 0, 0, "")


def test_inputs_belong_to_the_step_whose_phase_consumes_them():
    light = s.LightReading(level=0.1)
    touch = s.TouchReading(gesture="caress", intensity=3.0)
    messages = [
        _rec(K.user_profile(), s.UserProfile(user_id=None)),  # before any tick: step 0
        _rec(K.clock_tick(0), _tick(0, 0)),
        _rec(K.sensor("photosensor"), light),  # after WORLD: perceived in step 0
        _rec(K.clock_tick(1), _tick(0, 1)),
        _rec(K.sensor("touch"), touch),
        _rec(K.feedback(), s.Feedback(gesture="caress", reward=3.0, step=0)),  # perception's: made again
        _rec(K.clock_tick(2), _tick(0, 2)),
        _rec(K.stimulus("water"), s.Stimulus(name="water", present=True, source="perception")),  # an output
        _rec(K.user_profile(), s.UserProfile(user_id="ana")),  # PERCEIVE: the dopamine of step 0 reads it
        _rec(K.stimulus("broccoli"), s.Stimulus(name="broccoli", present=True)),  # injected after PERCEIVE
        _rec(K.feedback(), s.Feedback(gesture="hit", reward=-2.0)),  # injected, before VALUE
        _rec(K.clock_tick(4), _tick(0, 4)),
        _rec(K.feedback(), s.Feedback(gesture="hit", reward=-1.0)),  # injected after VALUE: next step
        _rec(K.decision(), s.Decision(step=0, t=0.0, action=None)),  # an output
    ]
    plan = plan_inputs(messages)
    assert [k for k, _ in plan[0]] == ["user/profile", "sensor/photosensor", "sensor/touch", "user/profile", "feedback"]
    assert [k for k, _ in plan[1]] == ["stimulus/broccoli", "feedback"]
    assert json.loads(plan[1][1][1])["reward"] == -1.0 and json.loads(plan[0][4][1])["reward"] == -2.0


def test_replay_config_replaces_the_input_services_and_embeds_a_router():
    raw = {
        "robot_id": "mini",
        "bus": {"mode": "client", "connect": ["tcp/10.0.0.1:27500"]},
        "services": [
            {"name": "simuser", "class": "services.simuser:SimulatedUser"},
            {"name": "rfid", "class": "services.sensors:SensorService", "params": {"device": "rfid"}},
            {"name": "users", "class": "services.users:UserProfiles"},
            {"name": "dopamine", "class": "services.dopamine:DopamineService"},
        ],
    }
    out = replay_config(raw, "/x/rec.mcap", "tcp/127.0.0.1:9")
    enabled = [sv["name"] for sv in out["services"] if sv.get("enabled", True)]
    assert enabled == ["dopamine", "replay_inputs"]
    assert out["bus"]["mode"] == "embedded" and out["bus"]["endpoint"] == "tcp/127.0.0.1:9"
    assert raw["services"][0].get("enabled", True)  # the recording's own config is untouched


def _outputs(values: list[float], preview_at: int | None = None) -> Outputs:
    msgs = []
    for step, x in enumerate(values):
        msgs.append(
            _rec(K.dopamine("eat"), s.Dopamine(action="eat", step=step, t=step, dopamine=x, expected_reward=0.0))
        )
        msgs.append(_rec(K.decision(), s.Decision(step=step, t=step, action=None)))
        if step == preview_at:
            msgs.append(_rec(K.decision(), s.Decision(step=step, t=step, action="eat", preview=True)))
        msgs.append(_rec(K.motivation(), s.Motivation(step=step, t=step, intensities={})))  # not compared
    return Outputs.of(msgs)


def test_compare_finds_the_first_step_and_key_that_differ():
    a = _outputs([0.0, 0.5, 1.0, 2.0])
    assert compare(a, _outputs([0.0, 0.5, 1.0, 2.0])) is None and a.count == 8
    diff = compare(a, _outputs([0.0, 0.5, 1.25, 3.0]))
    assert (diff.step, diff.key) == (2, "dopamine/eat") and "dopamine recorded 1.0, replayed 1.25" in diff.what
    short = compare(a, _outputs([0.0, 0.5]))
    assert (short.step, short.key) == (2, "decision")
    with_preview = _outputs([0.0, 0.5, 1.0, 2.0], preview_at=1)
    assert compare(with_preview, a) is None  # previews are not compared...
    assert with_preview.preview_decisions == [(1, "eat")]  # ...but counted


def test_info_counts_steps_and_rates_per_topic(tmp_path):
    path = tmp_path / "rates.mcap"
    w = RecordingWriter(path, RunInfo(robot_id="mini"))
    for step in range(11):  # a step every 100 ms, two dopamine messages per step
        t = step * 100_000_000
        w.write(K.clock_tick(0), _tick(step, 0), t, None, step)
        for i, action in enumerate(("eat", "eat")):
            w.write(
                K.dopamine(action),
                s.Dopamine(action=action, step=step, t=step, dopamine=0.0, expected_reward=0.0)
                .model_dump_json()
                .encode(),
                t + 1000 + i,
                None,
                step,
            )
    w.close()
    info = summarize(open_recording(path))
    topics = {t["key"]: t for t in info["topics"]}
    assert info["steps"] == 11 and (info["first_step"], info["last_step"]) == (0, 10)
    assert abs(info["duration"] - 1.0) < 1e-3 and info["messages"] == 33
    assert topics[K.clock_tick(0)]["rate_hz"] == 10.0 and topics[K.clock_tick(0)]["schema"] == "Tick"
    assert topics[K.dopamine("eat")]["count"] == 22 and 20.0 < topics[K.dopamine("eat")]["rate_hz"] < 21.1


def test_info_of_a_recording_without_ticks_counts_its_steps_and_the_mode_the_recorder_saw(tmp_path):
    # `minibus record --topics decision` of a running robot: no RunInfo mode (not started by
    # `up`), no tick recorded; the recorder still followed the ticks (step, mode)
    path = tmp_path / "decisions.mcap"
    w = RecordingWriter(path, RunInfo(robot_id="mini"))
    w.write(K.decision(), s.Decision(step=2, t=2.0, action=None).model_dump_json().encode(), 10, None, None)
    for step in range(3, 8):  # written before its first tick: step None (sequence 0), not a step
        w.write(
            K.decision(),
            s.Decision(step=step, t=float(step), action="eat").model_dump_json().encode(),
            100 + step,
            None,
            step,
        )
    w.observed_mode = "realtime"
    w.close()
    info = summarize(open_recording(path))
    assert info["mode"] == "realtime"
    assert info["steps"] == 5 and (info["first_step"], info["last_step"]) == (3, 7)
    empty = tmp_path / "nothing-in-a-step.mcap"
    w = RecordingWriter(empty, RunInfo(robot_id="mini"))
    w.write(K.decision(), s.Decision(step=2, t=2.0, action=None).model_dump_json().encode(), 10, None, None)
    w.close()
    info = summarize(open_recording(empty))
    assert info["mode"] == "unknown" and info["steps"] == 0  # no tick seen: nothing to say
