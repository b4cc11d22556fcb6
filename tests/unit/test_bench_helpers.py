"""The benchmarks share one latency-robot helper (benchmarks/runtime.py) instead of each
repeating the robot's start, readiness wait and cleanup."""

from __future__ import annotations

import ast
import contextlib
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parents[2] / "benchmarks"


def _calls(path: Path) -> list[str]:
    names = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Call):
            f = node.func
            names.append(f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", ""))
    return names


def test_record_and_view_use_the_shared_latency_robot():
    sys.path.insert(0, str(BENCH))
    try:
        import runtime
    finally:
        sys.path.remove(str(BENCH))
    assert isinstance(runtime.latency_robot(None, BENCH, BENCH), contextlib.AbstractContextManager)
    for name in ("record.py", "view.py", "runtime.py"):
        calls = _calls(BENCH / name)
        assert "latency_robot" in calls, name
        # the start-up sequence lives in the helper only
        assert calls.count("wait_alive") == (1 if name == "runtime.py" else 0), name
        assert calls.count("Watcher") == (1 if name == "runtime.py" else 0), name
