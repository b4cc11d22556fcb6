"""Liveliness policy: seeded blink times, no blink while sleeping, breathing rate by state."""

import numpy as np
import pytest

from services.idle_motion import IdleMotion, IdleMotionSettings, breathing_rate


def run(settings, steps, sleeping=lambda t: False, deficits=lambda t: {}, seed=3):
    live = IdleMotion(settings, np.random.default_rng(seed))
    return [(t, r) for t in range(steps) for r in live.step(float(t), deficits(t), sleeping(t))]


def blinks(trace):
    return [t for t, r in trace if r.name == "blink"]


def test_blinks_are_periodic_with_jitter_and_reproducible():
    s = IdleMotionSettings(blink_period=4.0, blink_jitter=1.5)
    times = blinks(run(s, 200))
    assert times == blinks(run(s, 200))
    assert times != blinks(run(s, 200, seed=4))
    gaps = np.diff(times)
    assert gaps.min() >= 3 and gaps.max() <= 6  # 4 ± 1.5 s, on whole steps
    assert 3.6 <= gaps.mean() <= 4.9
    assert len(set(gaps)) > 1  # jitter


def test_never_blinks_while_sleeping():
    s = IdleMotionSettings(blink_period=3.0, blink_jitter=0.0)
    trace = run(s, 40, sleeping=lambda t: 10 <= t < 30)
    times = blinks(trace)
    assert not [t for t in times if 10 <= t < 30]
    assert times[:3] == [3, 6, 9] and times[3] == 33  # rescheduled from waking up (t=30)


def test_breathing_is_slower_asleep_and_faster_with_deficits():
    s = IdleMotionSettings(rate_calm=0.2, rate_stressed=0.5, sleep_factor=0.6, rate_step=0.02)
    calm = breathing_rate(s, {"hunger": 0.0}, False)
    stressed = breathing_rate(s, {"hunger": 90.0, "thirst": 10.0}, False)
    asleep = breathing_rate(s, {"fatigue": 0.0}, True)
    assert calm == pytest.approx(0.2) and stressed == pytest.approx(0.48) and asleep == pytest.approx(0.12)
    assert asleep < calm < breathing_rate(s, {"hunger": 50.0}, False) < stressed


def test_breathe_is_resent_on_a_rate_change_or_before_it_runs_out():
    s = IdleMotionSettings(breathe_duration=5.0, blink_period=100.0, blink_jitter=0.0)
    trace = run(s, 12, deficits=lambda t: {"hunger": 0.0 if t < 8 else 80.0})
    breathes = [(t, r.params["rate"], r.duration) for t, r in trace if r.name == "breathe"]
    # t=0 first, t=4 renewal (one step before t=5), t=8 the rate jumps
    assert breathes == [(0, 0.2, 5.0), (4, 0.2, 5.0), (8, pytest.approx(0.44), 5.0)]


def test_invalid_settings_are_refused():
    with pytest.raises(ValueError):
        IdleMotionSettings(blink_period=2.0, blink_jitter=3.0)
    with pytest.raises(ValueError):
        IdleMotionSettings(rate_calm=0.6, rate_stressed=0.5)


def test_the_managers_params_are_its_policys_settings_field_by_name():
    """The params were copied into the policy's settings field by field, by position."""
    from minibus.errors import ConfigError
    from minibus.testing import service
    from services.idle_motion import IdleMotionManager

    params = {
        "blink_period": 5.0,
        "blink_jitter": 0.25,
        "blink_duration": 0.75,
        "rate_calm": 0.1,
        "rate_stressed": 0.9,
        "sleep_factor": 0.5,
        "rate_step": 0.05,
        "breathe_duration": 7.0,
    }
    svc = service(IdleMotionManager, "idle_motion", params)
    assert svc.policy.s is svc.config and svc.policy.s.model_dump(include=set(params)) == params
    with pytest.raises(ConfigError, match="invalid params: need 0 < rate_calm <= rate_stressed"):
        service(IdleMotionManager, "idle_motion", {"rate_calm": 0.6, "rate_stressed": 0.5})
