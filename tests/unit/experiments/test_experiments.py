"""The paper's five experiments: docs/model.md §8's properties, asserted from the metrics.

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


@pytest.fixture(scope="module")
def anticipation_metrics(setup):
    return metrics("anticipation", setup)


@pytest.mark.slow
def test_anticipation(anticipation_metrics):
    m = anticipation_metrics
    r1, r100 = m["rounds"]["1"], m["rounds"]["100"]
    assert set(m["rounds"]) == {"1", "30", "70", "100", "150"}
    # round 1: the reward, not the stimulus, releases dopamine
    assert r1["reward_peak"] > 1.0 and r1["reward_peak"] > 10 * max(r1["stimulus_peak"], 0.01)
    # round 100: the stimulus now carries the peak
    assert r100["stimulus_peak"] > r100["reward_peak"] > 0
    assert r100["stimulus_peak"] > 2.0
    assert m["expected_reward_rises"] is True


@pytest.mark.slow
def test_the_reward_is_predicted_at_any_delay(anticipation_metrics):
    # issue 7, seen 1: 25 (ST, RT) pairs, ST 40-150 s, RT - ST 150-300 s, whole seconds
    sw = anticipation_metrics["sweep"]
    delays = [rt - st for st, rt in sw["pairs"]]
    assert len(delays) == 25 and any(d % 20 for d in delays)
    assert all(40 <= st <= 150 and 150 <= rt - st <= 300 for st, rt in sw["pairs"])
    for eta in ("0.995", "1.0"):  # also without the η^Δ discount
        e = sw["eta"][eta]
        assert e["min_stimulus_minus_reward"] > 0, (eta, e)
        for d, ratio in zip(delays, e["reward_ratio"]):
            assert ratio <= 0.3, (eta, d, ratio)  # the condition, every pair
        assert e["passing"] == e["total"] == 25


@pytest.mark.slow
def test_a_reward_1_s_after_a_microstate_boundary_is_predicted():
    # issue 7, seen 1 (the pair the sweep left at 37 %): ST 40 / RT 241 has a 1 s
    # microstate before the reward; it enters the trace as a whole one when the reward
    # closes it, and the reward is predicted like any other (also with η = 1)
    base = [
        "anticipation.stimulus_time=40",
        "anticipation.reward_time=241",
        "anticipation.rounds=100",
        "anticipation.sweep_pairs=0",
    ]
    for extra in ([], ["dopamine.eta=1.0"]):
        m = metrics("anticipation", load_setup(overrides=base + extra))["rounds"]
        assert m["100"]["reward_peak"] <= 0.3 * m["1"]["reward_peak"], extra
        assert m["100"]["stimulus_peak"] > m["100"]["reward_peak"], extra
    # only the elapsed second in the trace: it learns slowly and the condition fails
    m = metrics("anticipation", load_setup(overrides=base + ["dopamine.closed_microstate_trace=elapsed"]))["rounds"]
    assert m["100"]["reward_peak"] > 0.3 * m["1"]["reward_peak"]


@pytest.mark.slow
def test_a_reward_inside_a_microstate_is_predicted():
    # issue 7, seen 1: 120/330 (the reward in the middle of microstate 10), also with η = 1
    for extra in ([], ["dopamine.eta=1.0"]):
        m = metrics(
            "anticipation",
            load_setup(
                overrides=[
                    "anticipation.stimulus_time=120",
                    "anticipation.reward_time=330",
                    "anticipation.rounds=100",
                    "anticipation.sweep_pairs=0",
                ]
                + extra
            ),
        )["rounds"]
        assert m["100"]["reward_peak"] <= 0.3 * m["1"]["reward_peak"], extra
        assert m["100"]["stimulus_peak"] > m["100"]["reward_peak"], extra


def test_the_sweep_condition_can_fail():
    # the onset grid of the starting reading (the reward never closes its microstate)
    # leaves most of the delays unpredicted: the same sweep fails
    old = load_setup(
        overrides=["dopamine.reward_closes_microstate=false", "anticipation.rounds=1", "anticipation.sweep_pairs=10"]
    )
    e = metrics("anticipation", old)["sweep"]["eta"]["1.0"]
    assert e["passing"] < e["total"] and e["worst_reward_ratio"] > 0.3


@pytest.mark.slow
def test_learning_has_the_papers_pace(anticipation_metrics):
    # issue 7, seen 2: round 30 already responds to the stimulus, the reward peak has
    # fallen below round 1's, round 100 is converged and no weight overshoots its reward
    m = anticipation_metrics
    r = m["rounds"]
    pace = m["pace"]
    assert pace["stimulus_30_over_100"] >= 0.25
    assert r["30"]["reward_peak"] < r["1"]["reward_peak"]
    assert pace["change_100_150"] <= 0.10
    assert pace["overshoot"] <= 0.10


def test_the_pace_conditions_can_fail():
    # λ per step (the starting reading): no stimulus response at round 30, still
    # growing after round 100, the onset weight overshoots the reward
    pace = metrics(
        "anticipation",
        load_setup(overrides=["dopamine.trace_decay=step", "dopamine.trace_input=unit", "anticipation.sweep_pairs=0"]),
    )["pace"]
    assert pace["stimulus_30_over_100"] < 0.25
    assert pace["change_100_150"] > 0.10 and pace["overshoot"] > 0.10


@pytest.fixture(scope="module")
def timing_metrics(setup):
    return metrics("timing", setup)


def test_timing_early_and_late(timing_metrics):
    m = timing_metrics
    for case in ("early", "late"):
        c = m[case]
        assert c["passes"] is True, (case, c)
        assert c["dip"] < 0 and c["burst"] > 0
    # the cases are what they say: at least 60 s from the learned delay
    assert m["early"]["expected_time"] - m["early"]["reward_time"] >= 60
    assert m["late"]["reward_time"] - m["late"]["expected_time"] >= 60
    assert abs(m["on_time"]["reward_time"] - m["on_time"]["expected_time"]) <= 1


def test_timing_on_time_control(setup, timing_metrics):
    # issue 7, seen 3: a reward at the learned delay is predicted: no dip below
    # -dip_threshold x u and a burst of at most burst_ratio x u (u: the unexpected reward)
    p = setup.params["timing"]
    m = timing_metrics
    u = m["unexpected_burst"]
    on = m["on_time"]
    assert on["passes"] is True, on
    assert on["dip"] >= -p.dip_threshold * u and on["burst"] <= p.burst_ratio * u
    # and the same round labelled early or late fails
    on = {**on, "unexpected_burst": u}
    assert not timing.passes("early", on, p) and not timing.passes("late", on, p)
    assert m["training"]["draw"] == "coupled" and m["training"]["delay_std"] == 0
    assert m["training"]["stimulus_std"] > 15  # at random moments


def test_timing_on_time_control_fails_with_spread_delays():
    # drawn independently, the training delays spread by 35 s: the value around the
    # expected time falls over several microstates and an on-time reward is still 83 %
    # of a surprise (docs/model.md §8); early and late keep the paper's pattern
    m = metrics("timing", load_setup(overrides=["timing.draw=independent"]))
    u = m["unexpected_burst"]
    assert m["early"]["passes"] and m["late"]["passes"]
    assert m["on_time"]["passes"] is False and m["on_time"]["burst"] > 0.3 * u
    # a few seconds of jitter on a coupled delay are enough to lose the control too
    m = metrics("timing", load_setup(overrides=["timing.delay_jitter=10"]))
    assert m["on_time"]["passes"] is False and m["early"]["passes"] and m["late"]["passes"]


def test_timing_conditions_reject_the_wrong_label(setup, timing_metrics):
    # issue 7, seen 3: whatever the on-time round measures, it cannot pass as both
    # itself and early or late, and each early/late round fails the on-time label
    p = setup.params["timing"]
    m = timing_metrics
    u = m["unexpected_burst"]
    for case in ("early", "late"):
        c = {**m[case], "unexpected_burst": u}
        assert timing.passes(case, c, p) and not timing.passes("on_time", c, p)
    on = {**m["on_time"], "unexpected_burst": u}
    assert timing.passes("on_time", on, p) != timing.passes("early", on, p)
    assert timing.passes("early", on, p) == timing.passes("late", on, p)
    # a predicted on-time reward (no dip, a burst of pleasure only) fails early and late
    quiet = {"dip": -0.01 * u, "burst": 0.2 * u, "unexpected_burst": u}
    assert timing.passes("on_time", quiet, p)
    assert not timing.passes("early", quiet, p) and not timing.passes("late", quiet, p)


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
        # the paper's candidate rule: an action whose own deficit is inactive never ran
        for a, d in reduces.items():
            if d not in s["deficits"]:
                assert s["dopamine"][a] == 0.0, (a, s)
        if {"hunger", "thirst"} & set(s["deficits"]):
            assert best in ("eat", "drink"), s  # hunger/thirst beat fatigue/boredom
        top = max(effect[a] for a, d in reduces.items() if d in s["deficits"])
        assert effect[best] == top and s["correct"] is True
    assert m["correct"] == 15


def test_wellbeing(setup, selection_result):
    # the model trained by the selection experiment (1000 rounds, same seed) drives the robot
    params = setup.params["wellbeing"].model_copy(update={"seeds": 0})  # no baselines here
    res = wellbeing.run(
        setup.config, params, np.random.default_rng(SEED), engine=copy.deepcopy(selection_result.engine)
    )
    m = res.metrics
    # the runtime's first published state is after step 0's drift (50 before it)
    assert 49.0 < m["initial"] < 50.0 and len(m["wellbeing"]) == 300
    assert m["mean_60_300"] >= 88.0
    assert np.mean(m["wellbeing"][:10]) < np.mean(m["wellbeing"][50:60])  # rises from 50
    assert min(m["wellbeing"][60:]) > 70.0


def test_wellbeing_trains_its_own_model(setup):
    m = metrics("wellbeing", load_setup(overrides=["wellbeing.seeds=0"]))
    assert m["mean_60_300"] >= 88.0


@pytest.mark.slow
def test_same_seed_same_metrics_bit_for_bit(setup):
    short = load_setup(
        overrides=["selection.rounds=30", "timing.rounds=30", "users.rounds=20", "anticipation.rounds=100"]
    )
    for name in ("anticipation", "timing", "users"):
        assert metrics(name, short, 3) == metrics(name, short, 3)
    a = run_one("selection", short, 3, progress=False).metrics
    b = run_one("selection", short, 3, progress=False).metrics
    assert a == b
    c = run_one("selection", short, 4, progress=False).metrics
    assert c != a


@pytest.mark.slow
def test_protocol_modules_are_seed_driven(setup):
    cfg = setup.config
    p = timing.TimingParams(draw="independent")
    one = timing.run(cfg, p, np.random.default_rng(1)).metrics
    two = timing.run(cfg, p, np.random.default_rng(2)).metrics
    assert one != two  # the random stimulus/reward times come from the generator
    p = timing.TimingParams()  # coupled: the same delay, at moments the generator draws
    one = timing.run(cfg, p, np.random.default_rng(1)).metrics
    two = timing.run(cfg, p, np.random.default_rng(2)).metrics
    assert one["training"] != two["training"]
    assert anticipation.AnticipationParams().rounds == 150
    assert users.UserAdaptationParams().rounds == 100 and selection.SelectionParams().rounds == 1000
