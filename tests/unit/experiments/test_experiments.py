"""The paper's five experiments: MODEL.md §8's properties, asserted from the metrics.

Every experiment runs with the paper's round counts (all of them are quick)."""

import copy

import numpy as np
import pytest

from minibus.experiments import anticipation, selection, timing, users, wellbeing
from minibus.experiments.runner import load_setup, run_one

SEED = 7


@pytest.fixture(scope="module")
def setup():
    return load_setup()


def metrics(name, setup, seed=SEED):
    return run_one(name, setup, seed, progress=False).metrics


def test_anticipation(setup):
    m = metrics("anticipation", setup)
    r1, r100 = m["rounds"]["1"], m["rounds"]["100"]
    assert set(m["rounds"]) == {"1", "30", "70", "100"}
    # round 1: the reward, not the stimulus, releases dopamine
    assert r1["reward_peak"] > 1.0 and r1["reward_peak"] > 10 * max(r1["stimulus_peak"], 0.01)
    # round 100: the stimulus now carries the peak
    assert r100["stimulus_peak"] > r100["reward_peak"] > 0
    assert r100["stimulus_peak"] > 2.0
    assert m["expected_reward_rises"] is True


def test_timing(setup):
    m = metrics("timing", setup)
    early, late = m["early"], m["late"]
    assert early["reward_peak"] > 0 and early["min_after_reward"] < 0
    assert late["min_before_reward"] < 0 and late["reward_peak"] > 0


def test_users(setup):
    m = metrics("users", setup)
    assert m["friendly"]["onset_dopamine"] > 0 and m["friendly"]["engages"] is True
    assert m["unfriendly"]["onset_dopamine"] < 0 and m["unfriendly"]["engages"] is False


@pytest.fixture(scope="module")
def selection_result(setup):
    return run_one("selection", setup, SEED, progress=False)


def test_selection(selection_result):
    m = selection_result.metrics
    assert m["total"] == 15 and len(m["situations"]) == 15
    effect = {"sleep": 8, "eat": 10, "drink": 10, "play": 6}
    reduces = {"sleep": "fatigue", "eat": "hunger", "drink": "thirst", "play": "boredom"}
    for s in m["situations"]:
        best = s["best"]
        assert reduces[best] in s["deficits"], s  # reduces an active deficit
        assert s["dopamine"][best] == max(s["dopamine"].values()) > 0
        if {"hunger", "thirst"} & set(s["deficits"]):
            assert best in ("eat", "drink"), s  # hunger/thirst beat fatigue/boredom
        top = max(effect[a] for a, d in reduces.items() if d in s["deficits"])
        assert effect[best] == top and s["correct"] is True
    assert m["correct"] == 15


def test_wellbeing(setup, selection_result):
    # the model trained by the selection experiment (1000 rounds, same seed) drives the robot
    params = setup.params["wellbeing"].model_copy(update={"seeds": 0})  # no baselines here
    res = wellbeing.run(setup.config, params, np.random.default_rng(SEED),
                        engine=copy.deepcopy(selection_result.engine))
    m = res.metrics
    assert m["initial"] == 50.0 and len(m["wellbeing"]) == 300
    assert m["mean_60_300"] >= 88.0
    assert np.mean(m["wellbeing"][:10]) < np.mean(m["wellbeing"][50:60])  # rises from 50
    assert min(m["wellbeing"][60:]) > 70.0


def test_wellbeing_trains_its_own_model(setup):
    m = metrics("wellbeing", load_setup(overrides=["wellbeing.seeds=0"]))
    assert m["mean_60_300"] >= 88.0


def test_same_seed_same_metrics_bit_for_bit(setup):
    short = load_setup(overrides=["selection.rounds=30", "timing.rounds=30",
                                  "users.rounds=20", "anticipation.rounds=100"])
    for name in ("anticipation", "timing", "users"):
        assert metrics(name, short, 3) == metrics(name, short, 3)
    a = run_one("selection", short, 3, progress=False).metrics
    b = run_one("selection", short, 3, progress=False).metrics
    assert a == b
    c = run_one("selection", short, 4, progress=False).metrics
    assert c != a


def test_protocol_modules_are_seed_driven(setup):
    cfg = setup.config
    p = timing.TimingParams()
    one = timing.run(cfg, p, np.random.default_rng(1)).metrics
    two = timing.run(cfg, p, np.random.default_rng(2)).metrics
    assert one != two  # the random stimulus/reward times come from the generator
    assert anticipation.AnticipationParams().rounds == 150
    assert users.UsersParams().rounds == 100 and selection.SelectionParams().rounds == 1000


def test_a_reward_inside_a_microstate_is_predicted_when_it_closes_it():
    # ST=120, RT=330: the reward falls in the middle of microstate 10
    base = ["anticipation.stimulus_time=120", "anticipation.reward_time=330",
            "anticipation.rounds=100"]
    closes = load_setup(overrides=base + ["dopamine.reward_closes_microstate=true"])
    m = metrics("anticipation", closes)["rounds"]
    assert m["100"]["reward_peak"] < m["1"]["reward_peak"] / 4
    assert m["100"]["stimulus_peak"] > 5 * m["100"]["reward_peak"]
    # on the onset's grid (the default) the reward stays a surprise: documented trade-off
    grid = metrics("anticipation", load_setup(overrides=base))["rounds"]
    assert grid["100"]["reward_peak"] == pytest.approx(grid["1"]["reward_peak"], rel=0.05)
    assert grid["100"]["stimulus_peak"] > grid["100"]["reward_peak"]
