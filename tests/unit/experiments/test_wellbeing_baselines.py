"""Well-being with baselines (issue 7, "what was seen" 5: on the paper's protocol a model
with random positive weights does as well as the trained one; a variant where the
decision matters must separate them)."""

import copy

import numpy as np
import pytest

from minibus.experiments import selection, wellbeing
from minibus.experiments.runner import load_setup
from minibus.model.dopamine import DopamineEngine
from minibus.model.arbiter import candidates

SEED = 7


@pytest.fixture(scope="module")
def setup():
    return load_setup()


@pytest.fixture(scope="module")
def trained(setup):
    engine = DopamineEngine(setup.config)
    selection.train(engine, setup.params["selection"], np.random.default_rng(SEED))
    return engine


def test_trained_beats_random_weights_when_the_user_shows_several_stimuli(setup, trained):
    p = setup.params["wellbeing"]
    assert p.seeds == 10
    base = wellbeing.baselines(trained, p, np.random.default_rng(SEED),
                               policies=("trained", "random"))
    several, paper = base["users"]["several"], base["users"]["paper"]
    assert len(several["trained"]["means"]) == 10
    # the variant separates them: by >= 3 points over 10 seeds, and seed by seed mostly
    assert base["advantage"]["several"] >= 3.0
    wins = sum(t > r for t, r in zip(several["trained"]["means"], several["random"]["means"]))
    assert wins >= 8
    # while the trained model stays around the paper's 90 on the paper's protocol
    assert paper["trained"]["mean"] >= 88.0


def test_the_variant_condition_fails_for_a_model_that_has_not_learned(setup, trained):
    p = setup.params["wellbeing"].model_copy(update={"seeds": 5})
    fake = wellbeing.random_positive(trained, np.random.default_rng(1))
    base = wellbeing.baselines(fake, p, np.random.default_rng(SEED),
                               policies=("trained", "random"), users=("several",))
    assert base["advantage"]["several"] < 3.0


def test_every_policy_is_reported_on_both_users(setup, trained):
    p = setup.params["wellbeing"].model_copy(update={"seeds": 1, "steps": 200})
    res = wellbeing.run(setup.config, p, np.random.default_rng(SEED),
                        engine=copy.deepcopy(trained))
    base = res.metrics["baselines"]
    assert set(base["users"]) == {"paper", "several"}
    for user in ("paper", "several"):
        assert set(base["users"][user]) == {"trained", "untrained", "random", "oracle"}
        for row in base["users"][user].values():
            assert len(row["means"]) == 1 and 0 < row["mean"] <= 100
    # learning matters: an untrained robot regulates worse than the trained one
    assert base["users"]["paper"]["untrained"]["mean"] < base["users"]["paper"]["trained"]["mean"]
    assert set(res.metrics["pass"]) == {"paper", "several"}
    again = wellbeing.run(setup.config, p, np.random.default_rng(SEED),
                          engine=copy.deepcopy(trained))
    assert again.metrics == res.metrics  # same seed, same numbers


def test_the_oracle_takes_the_largest_active_deficit(setup):
    cfg = setup.config
    p = setup.params["wellbeing"].model_copy(update={"steps": 40, "initial_deficit": 50.0})
    out = wellbeing.simulate(None, p, np.random.default_rng(0), "several", config=cfg)
    d = np.array([[50.0] * cfg.n] + out["deficits"])
    for i, a in enumerate(out["running"]):
        before = d[i]
        if a >= 0 and (i == 0 or out["running"][i - 1] != a):  # a new choice
            assert before[a] >= before.max() - cfg.arbiter.margin - 1.0


def test_candidates_follow_the_papers_rule(setup):
    cfg = setup.config
    perceived = np.array([True, True, False, True])
    d = np.array([50.0, 10.0, 60.0, 21.0])
    assert candidates(cfg, d, perceived).tolist() == [True, False, False, True]


@pytest.mark.parametrize("override, message", [
    ("wellbeing.visit_gap_min=50", "visit_gap_min must not exceed visit_gap_max"),
    ("wellbeing.seeds=-1", "wellbeing.seeds"),
    ("wellbeing.offer_probability=0", "wellbeing.offer_probability"),
])
def test_bad_values_are_one_line_errors(override, message, tmp_path, capsys):
    from minibus.cli.main import main

    assert main(["experiment", "wellbeing", "--out", str(tmp_path), "--set", override]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err
