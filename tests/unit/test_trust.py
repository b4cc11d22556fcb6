"""The plausibility bounds and rate limits of minibus.bus.trust, with numbers."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from minibus.bus.schemas import ActionStatus, Decision, Feedback, Motivation, Tick
from minibus.bus.trust import RateLimiter, TrustSettings, check

S = TrustSettings()


def test_steps_must_be_near_the_current_step():
    tick = Tick(step=10**15, phase=4, t=0.0, dt=1.0, mode="sim")
    assert "outside 7 ± 300" in check(tick, 7, S)
    assert check(Tick(step=307, t=0.0, dt=1.0, mode="sim"), 7, S) is None
    assert check(Tick(step=10**15, t=0.0, dt=1.0, mode="sim"), None, S) is None  # no step yet: anything
    assert check(Motivation(step=0, t=0, intensities={}), 301, S) is not None  # far behind too


def test_values_must_be_finite_and_bounded():
    assert "reward" in check(Feedback(gesture="caress", reward=1.7e308), 0, S)
    assert check(Feedback(gesture="hit", reward=-100.0), 0, S) is None
    assert "intensities.eat" in check(Motivation(step=0, t=0, intensities={"eat": 2e6}), 0, S)
    assert "anticipation.eat" in check(Motivation(step=0, t=0, intensities={}, anticipation={"eat": -2e6}), 0, S)
    assert check(Decision(step=0, t=0, action="eat", intensity=3.0), 0, S) is None
    assert "effect" in check(ActionStatus(action="eat", state="running", effect={"hunger": 1e9}), 0, S)
    assert "effect" in check(ActionStatus(action="eat", state="running", effect={"hunger": -1.0}), 0, S)


def test_settings_are_validated():
    assert TrustSettings.of({"trust": {"max_reward": 5}}).max_reward == 5
    with pytest.raises(ValidationError):
        TrustSettings.of({"trust": {"step_window": 0}})
    with pytest.raises(ValidationError):
        TrustSettings.of({"trust": {"unknown": 1}})


def test_rate_limiter_allows_a_burst_then_the_rate_per_source():
    lim = RateLimiter(rate=2.0, burst=3)
    assert [lim.allow("a", 0.0) for _ in range(5)] == [True, True, True, False, False]
    assert lim.allow("b", 0.0)  # another source has its own bucket
    assert not lim.allow("a", 0.4) and lim.allow("a", 0.5)  # 2 a second: one more after 0.5 s
    assert [lim.allow("a", 10.0) for _ in range(4)] == [True, True, True, False]  # never more than the burst


def test_rate_limiter_memory_is_bounded_by_max_sources():
    lim = RateLimiter(rate=1.0, burst=1, max_sources=8)
    for i in range(1000):
        lim.allow(f"invented{i}", 0.0)
    assert len(lim) == 8


def test_injected_stimuli_and_feedback_carry_no_step_and_pass_the_window_at_any_step():
    """`minibus pub feedback/stimulus` stamped step 0: after step 300 the robot refused them
    all (payload_rejected 'step 0 is outside 1052 ± 300') while pub said they were sent."""
    from argparse import Namespace

    from minibus.bus.keys import Keys
    from minibus.bus.schemas import Vocabulary
    from minibus.cli.pub import _build

    vocab = Vocabulary(stimuli=frozenset({"water"}), actions=frozenset({"drink"}))
    for args in (
        Namespace(kind="feedback", gesture="caress", intensity=5.0, user=None),
        Namespace(kind="stimulus", name="water", present=True),
    ):
        _, msg = _build(args, Keys("mini"), vocab)
        assert msg.step is None
        assert check(msg, 1052, S) is None
    assert check(Feedback(gesture="hit", reward=-1.0, step=0), 1052, S) is not None  # a stamped one still is
