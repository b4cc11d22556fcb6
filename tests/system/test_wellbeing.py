"""`minibus experiment wellbeing` as a user runs it: its Fig. 8 run is the robot that
`minibus up --sim --in-process` runs with the same config, model and seed (issue 11: the
experiment used to run a robot loop and a user model of its own)."""

from __future__ import annotations

import json

import yaml

from minibus.experiments import wellbeing
from minibus.experiments.runner import load_setup
from tests.system.test_robot import ROBOT

STEPS = "120"


def test_the_experiments_run_is_minibus_up_in_process(cli_factory, tmp_path):
    cli = cli_factory(ROBOT)
    model = tmp_path / "mini.npz"
    res = cli.run("train", "--rounds", "200", "--seed", "2", "--out", str(model), config=False, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    out = tmp_path / "results"
    res = cli.run(
        "experiment",
        "wellbeing",
        "--model",
        str(model),
        "--out",
        str(out),
        "--seed",
        "3",
        "--set",
        "wellbeing.seeds=0",
        "--set",
        f"wellbeing.steps={STEPS}",
        config=False,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    metrics = json.loads((out / "wellbeing" / "metrics.json").read_text())
    assert (out / "wellbeing" / "wellbeing.png").stat().st_size > 10_000

    # the same robot by hand: the paper's user, the model, the experiment's run seed
    setup = load_setup()
    params = setup.params["wellbeing"]
    scenario = tmp_path / "paper.yaml"
    scenario.write_text(yaml.safe_dump(wellbeing.scenario(params, "paper")))
    robot = cli_factory(wellbeing.robot_config(setup.config, params, scenario, "trained", ROBOT))
    summary_path = tmp_path / "summary.json"
    res = robot.run(
        "up",
        "--sim",
        "--in-process",
        "--steps",
        STEPS,
        "--seed",
        str(metrics["run_seed"]),
        "--model",
        str(model),
        "--summary-json",
        str(summary_path),
        timeout=120,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    summary = json.loads(summary_path.read_text())
    assert metrics["wellbeing"] == summary["wellbeing"]
    assert metrics["initial"] == summary["initial_wellbeing"]
    assert sum(summary["actions"].values()) > 3  # the robot did something
