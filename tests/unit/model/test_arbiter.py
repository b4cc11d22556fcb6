"""Action selection (docs/model.md §7): greedy choice, ties, idling, hysteresis, exploration."""

import numpy as np
import pytest

from minibus.model.arbiter import Arbiter, choose_batch
from minibus.model.config import load_model_config

ALL = np.ones(4, dtype=bool)
D = np.array([30.0, 60.0, 40.0, 50.0])


def arbiter(*overrides):
    return Arbiter(load_model_config(overrides=list(overrides)).arbiter)


def test_highest_positive_motivation_wins():
    assert arbiter().decide(np.array([1.0, 3.0, 2.0, -1.0]), ALL, D) == 1


def test_only_candidates_count():
    cand = np.array([True, False, True, False])
    assert arbiter().decide(np.array([1.0, 3.0, 2.0, 5.0]), cand, D) == 2


def test_ties_go_to_the_larger_deficit():
    assert arbiter().decide(np.array([2.0, 2.0, 2.0, 1.0]), ALL, D) == 1
    assert arbiter().decide(np.array([2.0, 1.0, 2.0, 1.0]), ALL, D) == 2


def test_idle_when_nothing_is_worth_it():
    assert arbiter().decide(np.array([0.0, -1.0, 0.0, -2.0]), ALL, D) is None
    assert arbiter().decide(np.ones(4), np.zeros(4, bool), D) is None


def test_hysteresis_keeps_the_running_action():
    a = arbiter("arbiter.margin=0.5")
    M = np.array([1.0, 1.4, 0.0, 0.0])
    assert a.decide(M, ALL, D, running=0) == 0  # 1.4 does not beat 1.0 + 0.5
    M[1] = 1.6
    assert a.decide(M, ALL, D, running=0) == 1  # beaten by more than the margin


def test_running_action_stops_when_its_deficit_or_stimulus_goes():
    a = arbiter()
    seen = np.array([False, True, True, True])
    assert a.decide(np.array([5.0, 0.5, 0, 0]), seen, D, running=0, perceived=seen) == 1
    assert a.decide(np.array([5.0, -1, 0, 0]), seen, D, running=0, perceived=seen) is None


def test_running_action_with_zero_deficit_yields_to_a_free_choice():
    a = arbiter("arbiter.margin=10")
    d = D.copy()
    d[0] = 0.0
    # without hysteresis the better candidate wins although the margin is large
    assert a.decide(np.array([1.0, 2.0, 0, 0]), ALL, d, running=0) == 1


def test_epsilon_explores_untried_channels_but_never_negative_ones():
    a = arbiter("arbiter.epsilon=1.0")
    rng = np.random.default_rng(0)
    M = np.array([0.0, 0.0, -3.0, 0.0])
    untried = np.array([True, False, False, False])
    picks = {a.decide(M, ALL, D, rng=rng, untried=untried) for _ in range(200)}
    assert 2 not in picks and 0 in picks
    assert a.decide(M, ALL, D, rng=rng, untried=untried, explore=False) is None


def test_exploration_is_seeded():
    a = arbiter("arbiter.epsilon=0.5")
    M = np.array([1.0, 2.0, 0.5, 0.2])
    runs = [
        [a.decide(M, ALL, D, rng=rng) for _ in range(50)]
        for rng in (np.random.default_rng(3), np.random.default_rng(3))
    ]
    assert runs[0] == runs[1] and len(set(runs[0])) > 1


def test_softmax_prefers_high_motivation_and_can_idle():
    a = arbiter("arbiter.exploration=softmax", "arbiter.temperature=1.0")
    rng = np.random.default_rng(1)
    M = np.array([3.0, 0.0, -5.0, -5.0])
    picks = [a.decide(M, ALL, D, rng=rng) for _ in range(400)]
    assert picks.count(0) > picks.count(1) > 0 and 2 not in picks and None in picks


def test_batch_choice_matches_single_decisions():
    M = np.array([[1.0, 2.0, 0, 0], [0, 0, 0, 0], [3.0, 3.0, 0, 0]])
    cand = np.ones((3, 4), bool)
    d = np.array([D, D, [80.0, 20.0, 0, 0]])
    out = choose_batch(M, cand, d, np.zeros((3, 4), bool), None)
    assert out.tolist() == [1, -1, 0]


@pytest.mark.parametrize("kind", ["epsilon", "softmax"])
def test_batch_choice_only_picks_candidates(kind):
    rng = np.random.default_rng(5)
    M = rng.normal(size=(500, 4))
    cand = rng.random((500, 4)) < 0.5
    out = choose_batch(M, cand, np.ones((500, 4)), np.ones((500, 4), bool), rng, kind, 0.5)
    chosen = out >= 0
    assert cand[np.flatnonzero(chosen), out[chosen]].all()


@pytest.mark.parametrize("rule", ["own_deficit", "any_deficit"])
def test_candidate_rule_without_an_engine_is_the_engines(rule):
    from minibus.model.arbiter import candidates
    from minibus.model.dopamine import DopamineEngine

    cfg = load_model_config(overrides=[f"arbiter.candidates={rule}"])
    engine = DopamineEngine(cfg)
    rng = np.random.default_rng(5)
    for _ in range(200):
        d = rng.uniform(0, 60, cfg.n)
        seen = rng.random(cfg.n) < 0.5
        assert candidates(cfg, d, seen).tolist() == engine.motivation(d, seen)[1].tolist()
    # the paper's rule: broccoli seen while only thirsty is no candidate
    d, seen = np.array([0.0, 0.0, 50.0, 0.0]), np.array([False, True, False, False])
    assert candidates(cfg, d, seen)[1] == (rule == "any_deficit")
