"""The loop a process runs on changes nothing the robot does: the same run on uvloop and
on asyncio's own loop writes the same summary."""

import json
import sys

import pytest

from minibus.run.inprocess import simulate


@pytest.mark.skipif(sys.platform == "win32", reason="uvloop is not a dependency on Windows")
@pytest.mark.parametrize("seed", [0, 3])
def test_the_summary_is_the_same_on_either_loop(monkeypatch, seed):
    summaries = {}
    for kind in ("uvloop", "asyncio"):
        monkeypatch.setenv("MINIBUS_LOOP", kind)
        summary = simulate(120, seed=seed, log_level=None)
        assert summary["steps"] == 120 and summary["decisions"], summary  # a real run, decisions made
        summaries[kind] = json.dumps(summary, sort_keys=True)
    assert summaries["uvloop"] == summaries["asyncio"]
