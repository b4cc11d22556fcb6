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


def test_the_latency_robot_stays_hungry_enough_for_every_trial_to_decide():
    """benchmarks/runtime.py: with the paper's candidate rule eat is possible only while
    hunger is active, and the robot eats on the step after each trial. Seen: hunger 92 ->
    10.5 within the trials, then no trial led to a decision. Eating on every one of the
    trials' ~90 steps (the worst case) must leave hunger active."""
    from minibus.model.config import ModelConfig
    from minibus.model.homeostasis import Homeostasis

    sys.path.insert(0, str(BENCH))
    try:
        import runtime
    finally:
        sys.path.remove(str(BENCH))
    raw = runtime.robot_config(12345, latency=True)
    config = ModelConfig.from_mapping(raw)
    homeo = Homeostasis(config)
    initial = next(s for s in raw["services"] if s["name"] == "homeostasis")["params"]["initial"]
    homeo.set_deficits(initial)
    hunger = config.deficit_names.index("hunger")
    for _ in range(120):  # 120 steps of eating: more than the trials' 90 s budget at 1 s a step
        homeo.step(running="eat")
    assert homeo.active()[hunger], f"hunger {homeo.deficits[hunger]:.1f} no longer active"
