"""``minibus sweep`` killed with SIGKILL (its workers too) resumes where it stopped."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

from minibus.testing import poll_until

ARGS = ["sweep", "timing", "--grid", "dopamine.alpha_v=0.01,0.03,0.1,0.3", "--seeds", "1-3", "--set", "timing.rounds=8"]


def test_a_killed_sweep_resumes_without_rerunning_finished_runs(tmp_path):
    out = tmp_path / "sweep"
    argv = [sys.executable, "-m", "minibus.cli.main", *ARGS, "--out", str(out)]
    killed, resumed = argv + ["--jobs", "2"], argv + ["--jobs", "1"]
    with open(tmp_path / "err", "w") as err:
        proc = subprocess.Popen(killed, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=err, start_new_session=True)
    try:
        table = out / "runs.jsonl"
        poll_until(
            lambda: proc.poll() is not None or (table.exists() and table.read_text().count("\n") >= 1),
            90,
            "the first run of the sweep in its table",
            interval=0.02,
        )
        assert proc.poll() is None, (tmp_path / "err").read_text()
        os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its loky workers
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
    before = [json.loads(x) for x in table.read_text().splitlines()]
    assert 1 <= len(before) < 12  # killed mid-sweep
    done = subprocess.run(resumed, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert f"{12 - len(before)} runs" in done.stdout
    assert f"({len(before)} of 12 already in the table)" in done.stdout
    after = [json.loads(x) for x in table.read_text().splitlines()]
    assert after[: len(before)] == before  # finished runs kept as they were, not rerun
    assert len(after) == 12 and len({r["run_id"] for r in after}) == 12
    assert {(r["dopamine.alpha_v"], r["seed"]) for r in after} == {
        (a, s) for a in (0.01, 0.03, 0.1, 0.3) for s in (1, 2, 3)
    }
    assert (out / "runs.csv").read_text().count("\n") == 13
