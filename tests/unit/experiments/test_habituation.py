"""Habituation φ: a repeated onset inside the reward memory, measured against the first
exposure to the stimulus (issue 7, "what was seen" 4: φ had no observable effect
anywhere)."""

import numpy as np
import pytest

from minibus.experiments import habituation
from minibus.experiments.runner import load_setup, run_one

SEED = 7
NO_PHI = ["dopamine.phi_congruent=1", "dopamine.phi_inconsistent=1"]


def metrics(overrides=(), seed=SEED):
    return run_one("habituation", load_setup(overrides=list(overrides)), seed, progress=False).metrics


@pytest.fixture(scope="module")
def default():
    return metrics()


def test_measured_ratios_match_the_papers_phi(default):
    m = default
    assert m["congruent"]["ratio"] == pytest.approx(0.75, abs=0.05)
    assert m["inconsistent"]["ratio"] == pytest.approx(0.5, abs=0.05)
    assert m["control"]["ratio"] == pytest.approx(1.0, abs=0.05)  # outside the 30 s memory
    assert m["first_exposure_peak"] > 0.5  # a learned onset response to scale
    for c in ("congruent", "inconsistent", "control"):
        assert m[c]["ratio"] == m[c]["peak"] / m["first_exposure_peak"]
        assert m[c]["pleasure_at_onset"] == 0.0  # the first reward's pleasure has decayed
        assert m[c]["gap"] < m["memory_window"] or c == "control"
        assert m[c]["pass"] is True
    # the arbiter sees the same factor in the motivation at the repeated onset
    assert m["congruent"]["motivation_ratio"] == pytest.approx(0.75, abs=0.05)
    assert m["inconsistent"]["motivation_ratio"] == pytest.approx(0.5, abs=0.05)
    assert m["pass"] is True


def test_the_ratio_is_measured_not_built_in(default):
    # the reference (the first exposure) contains no φ: without the memory the repeat
    # releases what the first exposure did, so the protocol isolates φ
    for c in ("congruent", "inconsistent", "control"):
        assert default[c]["ratio_without_memory"] == pytest.approx(1.0, abs=1e-3)
    # 10 s after the reward the pleasure (Eq. 8) is still there: the same measurement
    # gives 0.84, not φ, and the experiment fails; without φ the repeated stimulus would
    # release more dopamine than the first one (what φ prevents, after Seitz et al.)
    m = metrics(["habituation.repeat_gap=10"])
    assert m["congruent"]["pleasure_at_onset"] > 0.5
    assert 0.8 < m["congruent"]["ratio"] < 0.9 and m["congruent"]["pass"] is False
    assert m["congruent"]["ratio_without_memory"] > 1.1
    assert m["inconsistent"]["pass"] is True  # the other slot's pleasure is not eat's
    assert m["pass"] is False


def test_phi_one_is_observable_and_fails_the_experiment(default):
    # issue 7, what was seen 4: these overrides gave bit-identical metrics everywhere
    m = metrics(NO_PHI)
    assert m != default
    assert m["congruent"]["ratio"] == pytest.approx(1.0, abs=1e-3)
    assert m["inconsistent"]["ratio"] == pytest.approx(1.0, abs=1e-3)
    assert m["congruent"]["pass"] is False and m["inconsistent"]["pass"] is False
    assert m["pass"] is False


def test_one_factor_at_a_time_fails_only_its_condition():
    m = metrics(["dopamine.phi_inconsistent=0.75"])
    assert m["congruent"]["pass"] is True and m["inconsistent"]["pass"] is False
    assert m["pass"] is False


@pytest.mark.slow
def test_a_repeat_outside_the_memory_is_not_habituated():
    m = metrics(["habituation.repeat_gap=45"])  # > memory_window (30 s)
    assert m["congruent"]["ratio"] == pytest.approx(1.0, abs=1e-3)
    assert m["pass"] is False
    # a longer memory reaches the control too
    m = metrics(["dopamine.memory_window=90"])
    assert m["control"]["ratio"] == pytest.approx(0.75, abs=1e-3)
    assert m["control"]["pass"] is False


def test_same_seed_same_metrics(default):
    assert metrics() == default


def test_bad_protocol_is_a_config_error():
    from minibus.errors import ConfigError

    cfg = load_setup().config
    with pytest.raises(ConfigError, match="different processes"):
        habituation.run(cfg, habituation.HabituationParams(other="feeding"), np.random.default_rng(0))
    with pytest.raises(ConfigError, match="unknown process"):
        habituation.run(cfg, habituation.HabituationParams(other="dancing"), np.random.default_rng(0))
