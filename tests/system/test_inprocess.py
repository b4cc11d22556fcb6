"""`minibus up --sim --in-process` and `--robots N` as a user runs them: the same
summary as the multi-process run, and a fleet on one router."""

from __future__ import annotations

import json
import re
import signal
import time

import pytest

from tests.system.test_robot import ROBOT


def summary_bytes(cli, tmp_path, name: str, *args: str) -> tuple[bytes, str]:
    out = tmp_path / f"{name}.json"
    res = cli.run("up", "--sim", *args, "--summary-json", str(out), timeout=120)
    assert res.returncode == 0, res.stderr[-3000:]
    return out.read_bytes(), res.stderr


@pytest.mark.parametrize("seed", ["1", "2"])
def test_in_process_summary_is_byte_identical_to_the_multi_process_one(cli_factory, tmp_path, seed):
    cli = cli_factory(ROBOT)
    multi, multi_err = summary_bytes(cli, tmp_path, f"multi-{seed}", "--steps", "120", "--seed", seed)
    single, single_err = summary_bytes(
        cli, tmp_path, f"single-{seed}", "--steps", "120", "--seed", seed, "--in-process"
    )
    assert single == multi
    summary = json.loads(single)
    assert summary["seed"] == int(seed) and summary["steps_recorded"] == 120
    for err in (multi_err, single_err):
        assert re.search(r"minibus: 120 steps in \d+\.\d\d s", err), err[-2000:]
    assert "in one process" in single_err and "in one process" not in multi_err


def test_a_fleet_writes_one_summary_per_robot(cli_factory, tmp_path):
    cli = cli_factory(ROBOT)
    out = tmp_path / "fleet.json"
    res = cli.run(
        "up", "--sim", "--steps", "40", "--robots", "3", "--seed", "4", "--summary-json", str(out), timeout=120
    )
    assert res.returncode == 0, res.stderr[-3000:]
    robots = json.loads(out.read_text())["robots"]
    assert sorted(robots) == ["mini-1", "mini-2", "mini-3"]
    assert all(s["steps_recorded"] == 40 for s in robots.values())
    assert len({json.dumps(s["wellbeing"]) for s in robots.values()}) == 3
    assert re.search(r"minibus: 3 robots, 120 robot-steps in \d+\.\d\d s", res.stderr), res.stderr[-2000:]


def test_bad_robot_count_is_one_line(cli_factory):
    cli = cli_factory(ROBOT)
    res = cli.run("up", "--sim", "--steps", "5", "--robots", "0")
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == ["minibus: error: --robots must be at least 1"]


def test_an_in_process_run_stopped_early_exits_cleanly_with_its_summary(cli_factory, tmp_path):
    # seen: SIGINT of `up --sim --in-process` printed a TimeoutError traceback and exited 1
    # after 5.6 s (the clock went on ticking while the summary waited for the last step)
    cli = cli_factory(ROBOT)
    out = tmp_path / "early.json"
    proc = cli.start("up", "--sim", "--in-process", "--steps", "1000000", "--summary-json", str(out))
    cli.wait_for(
        lambda: proc.poll() is not None or "up in one process" in proc.err_path.read_text(),
        30,
        "the in-process robot up",
    )
    time.sleep(1.5)  # some steps
    assert proc.poll() is None, proc.err_path.read_text()[-2000:]
    proc.send_signal(signal.SIGINT)
    _, err = cli.finish(proc, timeout=15)
    assert proc.returncode == 0, err[-3000:]
    assert "Traceback" not in err, err[-3000:]
    summary = json.loads(out.read_text())
    # the steps it completed, not the one in flight whose state had already come
    assert 0 < summary["steps_recorded"] == summary["steps"] == summary["steps_heard"] < 1000000
    assert len(summary["wellbeing"]) == summary["steps"]
    assert re.search(rf"minibus: {summary['steps']} steps in \d+\.\d\d s; well-being", err), err[-2000:]


def test_the_multi_process_summary_is_the_same_on_either_event_loop(cli_factory, tmp_path):
    cli = cli_factory(ROBOT)
    runs = {}
    for kind in ("uvloop", "asyncio"):
        cli.env["MINIBUS_LOOP"] = kind
        runs[kind], _ = summary_bytes(cli, tmp_path, f"loop-{kind}", "--steps", "120", "--seed", "5")
    del cli.env["MINIBUS_LOOP"]
    assert runs["uvloop"] == runs["asyncio"]
    assert json.loads(runs["uvloop"])["steps_recorded"] == 120
