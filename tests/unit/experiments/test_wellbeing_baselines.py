"""Well-being (Fig. 8) with baselines, through the runtime.

Issue 7, "what was seen" 5: on the paper's protocol random positive weights do as well as
the trained model; a variant where the decision matters must separate them. Issue 11:
the experiment ran a robot loop and a user model of its own; every run is now the
in-process robot (``minibus.run.inprocess.simulate``), so its numbers are the runtime's.
These tests run a couple of seeds (a robot run is ~0.5 s); the 10-seed figures are in
docs/model.md §8."""

import copy

import numpy as np
import pytest

from minibus.experiments import selection, wellbeing
from minibus.experiments.runner import load_setup
from minibus.model import persistence
from minibus.model.dopamine import DopamineEngine
from minibus.run.inprocess import simulate

SEED = 7
pytestmark = pytest.mark.slow  # 17 robot runs and more: seconds each on a loaded machine


@pytest.fixture(scope="module")
def setup():
    return load_setup()


@pytest.fixture(scope="module")
def trained(setup):
    engine = DopamineEngine(setup.config)
    selection.train(engine, setup.params["selection"], np.random.default_rng(SEED))
    return engine


@pytest.fixture(scope="module")
def two_seeds(setup, trained):
    """The whole experiment with 2 run seeds (17 robot runs, on 2 worker processes)."""
    p = setup.params["wellbeing"].model_copy(update={"seeds": 2})
    return wellbeing.run(
        setup.config, p, np.random.default_rng(SEED), engine=copy.deepcopy(trained), robot=setup.robot, jobs=2
    )


def test_the_fig8_run_is_the_runtimes_run(setup, trained, tmp_path):
    """The experiment's numbers are what the in-process robot gives with the same model,
    config and seed (nothing is computed by a loop of the experiment's own)."""
    p = setup.params["wellbeing"].model_copy(update={"seeds": 0, "steps": 120})
    res = wellbeing.run(setup.config, p, np.random.default_rng(SEED), engine=copy.deepcopy(trained), robot=setup.robot)
    scenario = tmp_path / "paper.yaml"
    import yaml

    scenario.write_text(yaml.safe_dump(wellbeing.scenario(p, "paper")))
    model = tmp_path / "trained.npz"
    persistence.save(model, trained)
    raw = wellbeing.robot_config(setup.config, p, scenario, "trained", setup.robot)
    summary = simulate(120, seed=res.metrics["run_seed"], config=raw, model=model)
    assert res.metrics["wellbeing"] == summary["wellbeing"]
    assert res.metrics["mean_60_300"] == pytest.approx(summary["mean_wellbeing_60_120"], abs=1e-5)
    assert res.series["running"] == summary["running"]
    # the runtime's services ran: the simulated user brought things, actions started
    assert sum(summary["stimuli"].values()) > 3 and sum(summary["actions"].values()) > 3


def test_every_policy_on_both_users_and_the_pass_conditions(two_seeds):
    m = two_seeds.metrics
    base = m["baselines"]
    assert len(base["seeds"]) == 2 and set(base["users"]) == {"paper", "several"}
    for user in ("paper", "several"):
        assert set(base["users"][user]) == {"trained", "untrained", "random", "oracle"}
        for row in base["users"][user].values():
            assert len(row["means"]) == 2 and all(0 < x <= 100 for x in row["means"])
    paper, several = base["users"]["paper"], base["users"]["several"]
    # Fig. 8: rises from 50 and stays around the paper's 90
    assert 45.0 < m["initial"] < 50.0 and len(m["wellbeing"]) == 300
    assert np.mean(m["wellbeing"][:10]) < np.mean(m["wellbeing"][50:60])
    assert m["mean_60_300"] >= 88.0 and paper["trained"]["mean"] >= 88.0
    # learning matters: an untrained robot regulates worse, with either user
    for user in (paper, several):
        assert user["untrained"]["mean"] < user["trained"]["mean"] - 2.0
    # the several user separates the trained model from random weights
    assert base["advantage"]["several"] >= 3.0
    assert m["conditions"] == {"rises": True, "fig8": True, "paper": True, "several": True} and m["pass"] is True


def test_the_several_condition_fails_for_random_weights_labelled_trained(setup, trained):
    # 4 seeds: with random weights in both places the advantage is noise (+0.1 here; one
    # random draw's run is 53, another's 74)
    p = setup.params["wellbeing"].model_copy(update={"seeds": 4})
    fake = wellbeing.random_positive(trained, np.random.default_rng(1))
    base = wellbeing.baselines(
        fake,
        p,
        np.random.default_rng(SEED),
        policies=("trained", "random"),
        users=("several",),
        robot=setup.robot,
        jobs=2,
    )
    assert base["advantage"]["several"] < 3.0
    m = {"initial": 50.0, "mean_60_300": 90.0, "baselines": base}
    assert wellbeing.conditions(m, p)["several"] is False


def test_the_paper_conditions_fail_for_an_untrained_model_labelled_trained(setup):
    p = setup.params["wellbeing"].model_copy(update={"seeds": 2})
    untrained = DopamineEngine(setup.config)
    base = wellbeing.baselines(
        untrained, p, np.random.default_rng(SEED), policies=("trained",), users=("paper",), robot=setup.robot, jobs=2
    )
    m = {"initial": 49.6, "mean_60_300": float(np.mean(base["users"]["paper"]["trained"]["means"])), "baselines": base}
    cond = wellbeing.conditions(m, p)
    assert cond["paper"] is False and cond["fig8"] is False


def test_the_rises_condition_fails_from_no_deficit(setup, trained):
    p = setup.params["wellbeing"].model_copy(update={"seeds": 0, "steps": 150, "initial_deficit": 0.0})
    m = wellbeing.run(
        setup.config, p, np.random.default_rng(SEED), engine=copy.deepcopy(trained), robot=setup.robot
    ).metrics
    assert m["initial"] > 99.0 and m["conditions"]["rises"] is False and m["pass"] is False


def test_same_seed_same_numbers_one_by_one_or_on_workers(setup, trained):
    p = setup.params["wellbeing"].model_copy(
        update={"seeds": 1, "steps": 80, "mean_from": 20, "visit_gap_min": 5.0, "visit_gap_max": 10.0}
    )
    runs = [
        wellbeing.baselines(
            trained,
            p,
            np.random.default_rng(3),
            policies=("random", "oracle"),
            users=("several",),
            robot=setup.robot,
            jobs=jobs,
        )
        for jobs in (1, 2)
    ]
    assert runs[0] == runs[1]
    other = wellbeing.baselines(
        trained, p, np.random.default_rng(4), policies=("random", "oracle"), users=("several",), robot=setup.robot
    )
    assert other["seeds"] != runs[0]["seeds"] and other["users"] != runs[0]["users"]


def test_each_run_is_a_robot_config(setup, tmp_path):
    p = setup.params["wellbeing"]
    paper, several = wellbeing.scenario(p, "paper"), wellbeing.scenario(p, "several")
    assert (paper["delay_min"], paper["delay_max"], paper["offer_probability"]) == (2.0, 8.0, 0.0)
    assert (several["delay_min"], several["delay_max"], several["offer_probability"], several["take_back"]) == (
        20.0,
        40.0,
        0.5,
        "all",
    )
    assert paper["attitude"] == several["attitude"] == "friendly"  # the runtime's default user
    raw = wellbeing.robot_config(setup.config, p, tmp_path / "s.yaml", "oracle", setup.robot)
    by_class = {s["class"]: s.get("params", {}) for s in raw["services"]}
    assert by_class[wellbeing.ARBITER]["policy"] == "largest_deficit"
    assert by_class[wellbeing.SIMUSER]["scenario"] == str(tmp_path / "s.yaml")
    assert by_class[wellbeing.DOPAMINE]["learning"] is True
    assert by_class["services.dopamine:DopamineService"]["checkpoint_every"] == 30  # the rest kept
    assert wellbeing.robot_config(setup.config, p, "x", "trained")["services"][0] == setup.robot["services"][0]
    raw = wellbeing.robot_config(setup.config, p, "x", "random")
    assert {s["class"]: s.get("params", {}) for s in raw["services"]}[wellbeing.ARBITER]["policy"] == "motivation"
    with pytest.raises(ValueError):
        wellbeing.robot_config(setup.config, p, "x", "psychic")


@pytest.mark.parametrize(
    "override, message",
    [
        ("wellbeing.visit_gap_min=50", "visit_gap_min must not exceed visit_gap_max"),
        ("wellbeing.seeds=-1", "wellbeing.seeds"),
        ("wellbeing.offer_probability=0", "wellbeing.offer_probability"),
        ("wellbeing.scenario=config/nope.yaml", "nope.yaml"),
        ("wellbeing.scenario=config/robot.yaml", "wellbeing.scenario config/robot.yaml (paper user): processes"),
    ],
)
def test_bad_values_are_one_line_errors(override, message, tmp_path, capsys):
    from minibus.cli.main import main

    assert main(["experiment", "wellbeing", "--out", str(tmp_path), "--set", override]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err
