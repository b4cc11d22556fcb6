"""Recording and proven replay through `minibus` subprocesses: `up --record`, `record`
stopped by Ctrl-C or killed, `info`, `replay --verify` of a fresh, a stored (golden) and
a tampered recording, and the one-line errors of bad recordings."""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from pathlib import Path

import yaml
from mcap.reader import make_reader

from minibus.bus.schemas import Decision
from minibus.config.runtime import REPO_ROOT, read_yaml
from minibus.record.recording import RecordingWriter, open_recording
from minibus.testing import Router

GOLDEN = REPO_ROOT / "tests" / "golden" / "sim-30.mcap"
ROBOT = read_yaml(REPO_ROOT / "config" / "robot.yaml")


def _one_line_error(res) -> str:
    assert res.returncode == 2, (res.returncode, res.stdout, res.stderr)
    lines = [line for line in res.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("minibus: error:") and "Traceback" not in res.stderr, res.stderr
    return lines[0]


def test_a_sim_recording_says_what_it_holds_and_verifies(cli_factory, tmp_path):
    cli = cli_factory(ROBOT)
    out = tmp_path / "run.mcap"
    res = cli.run("up", "--sim", "--steps", "20", "--seed", "5", "--record", str(out), timeout=180)
    assert res.returncode == 0, res.stderr
    assert f"to {out}" in res.stderr
    info = cli.run("info", str(out), "--json", config=False)
    assert info.returncode == 0, info.stderr
    s = json.loads(info.stdout)
    assert s["complete"] and s["mode"] == "sim" and s["seed"] == 5 and s["steps"] == 20
    counts = {t["key"].removeprefix("mini/mini/"): (t["count"], t["schema"]) for t in s["topics"]}
    assert counts["decision"] == (20, "Decision") and counts["homeostasis/state"] == (20, "HomeostasisState")
    assert counts["dopamine/eat"] == (20, "Dopamine") and counts["clock/tick/0"] == (20, "Tick")
    assert not any(k.startswith("health/") for k in counts)  # excluded by default
    table = cli.run("info", str(out), config=False)
    assert "steps:      20 (steps 0-19)" in table.stdout and "decision" in table.stdout
    res = cli.run("replay", str(out), "--verify", timeout=180, config=False)
    assert res.returncode == 0, (res.stdout, res.stderr)
    assert "verified: 20 steps, 120 decision, dopamine and homeostasis messages identical" in res.stdout


def test_the_golden_recording_verifies(cli_factory):
    cli = cli_factory(ROBOT)
    res = cli.run("replay", str(GOLDEN), "--verify", timeout=180, config=False)
    assert res.returncode == 0, (res.stdout, res.stderr)
    assert "verified: 30 steps" in res.stdout


def _tampered(path: Path, step: int, key: str) -> None:
    """A copy of the golden recording with one field of one message changed."""
    rec = open_recording(GOLDEN)
    w = RecordingWriter(path, rec.info, config=rec.config(), model=rec.model())
    for m in rec.messages():
        data = m.data
        if m.key == f"mini/mini/{key}" and json.loads(data)["step"] == step:
            msg = json.loads(data)
            msg["dopamine"] += 1e-9
            data = json.dumps(msg).encode()
        w.write(m.key, data, m.log_ns, m.publish_ns, m.step)
    w.close()


def test_a_tampered_recording_fails_at_its_step_and_key(cli_factory, tmp_path):
    cli = cli_factory(ROBOT)
    bad = tmp_path / "tampered.mcap"
    _tampered(bad, 17, "dopamine/drink")
    res = cli.run("replay", str(bad), "--verify", timeout=180, config=False)
    assert res.returncode == 1, (res.stdout, res.stderr)
    assert "differs at step 17, dopamine/drink: dopamine recorded" in res.stdout


def test_a_real_time_recording_says_which_preview_decisions_it_cannot_reproduce(cli_factory, tmp_path):
    """The golden run, marked real time, with a decision made on a stimulus between steps 10
    and 11 (a preview): the replay says it cannot make it, and compares everything else."""
    rec = open_recording(GOLDEN)
    rec.info.mode = "realtime"
    path = tmp_path / "realtime.mcap"
    w = RecordingWriter(path, rec.info, config=rec.config(), model=rec.model())
    for m in rec.messages():
        w.write(m.key, m.data, m.log_ns, m.publish_ns, m.step)
        if m.key == "mini/mini/decision" and json.loads(m.data)["step"] == 10:
            preview = Decision(step=10, t=10.0, action="eat", preview=True, reason="preview")
            w.write(m.key, preview.model_dump_json().encode(), m.log_ns + 1, None, m.step)
    w.close()
    res = cli_factory(ROBOT).run("replay", str(path), "--verify", timeout=180, config=False)
    assert res.returncode == 0, (res.stdout, res.stderr)
    assert "real-time recording, replayed step by step: its 1 preview decision(s)" in res.stderr
    assert "verified: 30 steps" in res.stdout


def test_bad_recordings_are_one_line_errors(cli_factory, tmp_path):
    cli = cli_factory(ROBOT)
    data = GOLDEN.read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[: len(data) // 2])
    (tmp_path / "foreign.mcap").write_bytes(b"\x00" * 4096)
    other_model = tmp_path / "other.npz"
    model = open_recording(GOLDEN).model()
    other_model.write_bytes(model[:-1] + bytes([model[-1] ^ 1]))
    newer = {**ROBOT, "arbiter": {**ROBOT["arbiter"], "epsilon": 0.2}}
    (tmp_path / "newer.yaml").write_text(yaml.safe_dump(newer))
    (tmp_path / "other-robot.yaml").write_text(yaml.safe_dump({**ROBOT, "robot_id": "other"}))
    cases = {
        ("replay", str(tmp_path / "cut.mcap"), "--verify"): "incomplete",
        ("info", str(tmp_path / "cut.mcap")): "incomplete",
        ("replay", str(tmp_path / "foreign.mcap"), "--verify"): "not an MCAP file",
        ("play", str(tmp_path / "foreign.mcap")): "not an MCAP file",
        ("replay", str(GOLDEN), "--verify", "--robot", "other"): "recording of robot 'mini', not 'other'",
        ("replay", str(GOLDEN), "--verify", "--config", str(tmp_path / "other-robot.yaml")): "robot 'other'",
        ("replay", str(GOLDEN), "--verify", "--config", str(tmp_path / "newer.yaml")): "another version of the config",
        ("replay", str(GOLDEN), "--verify", "--model", str(other_model)): "is not the model",
        ("info", str(tmp_path / "missing.mcap")): "no such file",
    }
    for argv, expected in cases.items():
        line = _one_line_error(cli.run(*argv, config=False))
        assert expected in line, (argv, line)
    recovered = cli.run("info", str(tmp_path / "cut.mcap"), "--recover", "--json", config=False)
    assert recovered.returncode == 0, recovered.stderr  # what it says of its run is still there
    assert json.loads(recovered.stdout)["attachments"] == ["config.json", "model.npz"]


def test_a_killed_recorder_leaves_its_chunks_and_ctrl_c_a_clean_file(cli_factory, tmp_path):
    cli = cli_factory(ROBOT)
    with Router() as router:
        session = router.session()
        stop = threading.Event()

        def publish() -> None:  # a busy bus: a decision every millisecond or so
            step = 0
            while not stop.is_set() and step < 200_000:
                session.put("mini/mini/decision", Decision(step=step, t=float(step), action=None).model_dump_json())
                step += 1
                time.sleep(0.001)  # the pace of a busy bus (what is recorded)

        talker = threading.Thread(target=publish, daemon=True)
        talker.start()
        try:
            killed_path, clean_path = tmp_path / "killed.mcap", tmp_path / "clean.mcap"
            killed = cli.start("record", str(killed_path), "--connect", router.endpoint)
            clean = cli.start("record", str(clean_path), "--connect", router.endpoint, "--progress")
            sizes = []

            def grew_twice() -> bool:  # the header, then at least two chunks (one a second)
                size = killed_path.stat().st_size if killed_path.exists() else 0
                if not sizes or size > sizes[-1]:
                    sizes.append(size)
                return len(sizes) >= 4

            cli.wait_for(grew_twice, 60, "two chunks in the killed recorder's file")
            os.kill(killed.pid, signal.SIGKILL)
            clean.send_signal(signal.SIGINT)
            _, err = cli.finish(clean, timeout=60)
            killed.wait(timeout=10)
        finally:
            stop.set()
            talker.join(timeout=5)
    assert clean.returncode == 0, err
    assert "minibus: recording" in err and "MiB" in err and "messages" in err  # progress on stderr
    with open(clean_path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics.message_count > 100 and summary.chunk_indexes
    assert killed.returncode == -signal.SIGKILL
    res = cli.run("info", str(killed_path), config=False)
    assert "incomplete" in _one_line_error(res)
    rec = open_recording(killed_path, recover=True)
    steps = [json.loads(m.data)["step"] for m in rec.messages()]
    assert len(steps) > 100 and steps == sorted(steps)
    assert rec.info.robot_id == "mini" and rec.config()["robot_id"] == "mini"
