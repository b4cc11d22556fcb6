"""`minibus up --sim --in-process` and `--robots N` as a user runs them: the same
summary as the multi-process run, and a fleet on one router."""

from __future__ import annotations

import json
import re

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
    single, single_err = summary_bytes(cli, tmp_path, f"single-{seed}", "--steps", "120", "--seed", seed,
                                       "--in-process")
    assert single == multi
    summary = json.loads(single)
    assert summary["seed"] == int(seed) and summary["steps_recorded"] == 120
    for err in (multi_err, single_err):
        assert re.search(r"minibus: 120 steps in \d+\.\d\d s", err), err[-2000:]
    assert "in one process" in single_err and "in one process" not in multi_err


def test_a_fleet_writes_one_summary_per_robot(cli_factory, tmp_path):
    cli = cli_factory(ROBOT)
    out = tmp_path / "fleet.json"
    res = cli.run("up", "--sim", "--steps", "40", "--robots", "3", "--seed", "4", "--summary-json", str(out),
                  timeout=120)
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
