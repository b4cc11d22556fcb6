"""A robot by config alone, through `minibus` subprocesses (issue 8).

What was seen on a7b92ce: a fifth process (`social`: deficit loneliness, stimulus caress,
action cuddle) trained 31/31, but `minibus up --sim` ended at well-being 55.6 with boredom
and loneliness at 100 and no play or cuddle ever started, and no error: perception knew
only broccoli and water as RFID tags, the simulated user sent caress as an RFID tag, no
cuddle service ran, and the idle robot kept asking for a caress it could not perceive.
"""

from __future__ import annotations

import copy
import json

import pytest

from minibus.config.runtime import REPO_ROOT, read_yaml

ROBOT = read_yaml(REPO_ROOT / "config" / "robot.yaml")

#: the one entry that adds the fifth process (its stimulus on the existing touch sensor)
SOCIAL = {
    "name": "social",
    "deficit": "loneliness",
    "ideal": 100,
    "rate": -0.3,
    "stimulus": "caress",
    "action": "cuddle",
    "effect": 6,
    "sensor": {"device": "touch", "gesture": "caress"},
    "ask": "I'm lonely, will you cuddle me?",
}
#: a sixth process on a new kind of sensor, registered by the config
COMFORT = {
    "name": "comfort",
    "deficit": "cold",
    "ideal": 100,
    "rate": -0.3,
    "stimulus": "blanket",
    "action": "snuggle",
    "effect": 6,
    "sensor": {"device": "thermal", "below": 0.3, "above": 0.4},
}
THERMAL = {
    "name": "thermal",
    "class": "services.sensors:SensorService",
    "group": "devices",
    "params": {"device": "thermal", "adapter": "hardware_adapters.mock.sensors:MockSensor"},
}


def five() -> dict:
    raw = copy.deepcopy(ROBOT)
    raw["processes"].append(SOCIAL)
    return raw


def six() -> dict:
    raw = five()
    raw["processes"].append(COMFORT)
    raw["devices"] = {"thermal": {"sense": "level"}}
    raw["services"].append(THERMAL)
    return raw


def trained_run(cli, tmp_path, *up: str, rounds: str = "1000") -> dict:
    model = tmp_path / "model.npz"
    res = cli.run("train", "--rounds", rounds, "--seed", "1", "--out", str(model), timeout=120)
    assert res.returncode == 0, res.stderr
    out = tmp_path / "summary.json"
    res = cli.run(
        "up",
        "--sim",
        "--steps",
        "300",
        "--seed",
        "0",
        "--model",
        str(model),
        *up,
        "--summary-json",
        str(out),
        timeout=120,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    assert "unknown_expression" not in res.stderr and "unknown_request" not in res.stderr
    return json.loads(out.read_text())


def test_a_fifth_process_is_one_entry_and_works_through_the_supervised_runtime(cli_factory, tmp_path):
    cli = cli_factory(five())
    summary = trained_run(cli, tmp_path)
    assert set(summary["deficits"]) == {"fatigue", "hunger", "thirst", "boredom", "loneliness"}
    assert summary["actions"].get("cuddle", 0) >= 1 and summary["actions"].get("play", 0) >= 1
    assert summary["stimuli"].get("caress", 0) >= 1
    assert summary["mean_wellbeing_60_300"] >= 85.0, summary["mean_wellbeing_60_300"]
    assert summary["final_deficits"]["loneliness"] < 50 and summary["final_deficits"]["boredom"] < 50


def test_a_sixth_process_on_a_sensor_kind_added_by_config(cli_factory, tmp_path):
    cli = cli_factory(six())
    summary = trained_run(cli, tmp_path, "--in-process", rounds="400")
    assert {"cuddle", "snuggle", "play"} <= set(summary["actions"])
    assert summary["stimuli"].get("blanket", 0) >= 1
    assert summary["mean_wellbeing_60_300"] >= 80.0, summary["mean_wellbeing_60_300"]


@pytest.mark.parametrize(
    "verb",
    [
        ("up", "--sim", "--steps", "3"),
        ("list", "--timeout", "0.1"),
        ("pub", "stimulus", "caress", "--on"),
        ("train", "--rounds", "1", "--out"),
        ("experiment", "selection", "--out"),
    ],
)
def test_a_stimulus_no_sensor_perceives_is_one_line_and_exit_2_for_every_verb(cli_factory, tmp_path, verb):
    raw = five()
    raw["services"] = [s for s in raw["services"] if s["name"] != "touch"]
    if verb[-1] == "--out":
        verb = (*verb, str(tmp_path / "out"))
    res = cli_factory(raw).run(*verb, timeout=30)
    assert res.returncode == 2, (res.stdout, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.stderr, res.stderr
    assert (
        "processes.social.sensor: no sensor service reads a 'touch' device, so stimulus 'caress' can never "
        "be perceived" in lines[0]
    )


def test_a_clock_dt_that_disagrees_is_refused(cli_factory):
    raw = copy.deepcopy(ROBOT)
    raw["clock"] = {**raw["clock"], "dt": 2.0}  # dopamine.dt and homeostasis.dt are 1
    res = cli_factory(raw).run("up", "--sim", "--steps", "3", timeout=30)
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert "clock.dt: 2 disagrees with homeostasis.dt and dopamine.dt (1)" in res.stderr


def test_pub_knows_the_configs_stimuli_and_device_kinds(cli_factory):
    cli = cli_factory(six())
    res = cli.run("pub", "sensor", "sonar", "1", timeout=30)
    assert (
        res.returncode == 2
        and "unknown sensor kind 'sonar'; known: camera, photosensor, rfid, thermal, touch" in res.stderr
    ), res.stderr
    res = cli.run("pub", "stimulus", "pizza", "--on", timeout=30)
    assert res.returncode == 2 and "unknown stimulus 'pizza'" in res.stderr and "blanket" in res.stderr, res.stderr


def test_echo_and_hz_know_a_sensor_kind_added_by_config(cli_factory):
    cli = cli_factory(six())
    for verb in (
        ("echo", "sensor/thermal", "--count", "1", "--timeout", "0.2"),
        ("hz", "sensor/thermal", "--count", "1"),
    ):
        res = cli.run(*verb, "--connect", "tcp/127.0.0.1:1", timeout=30)  # nobody there: it gives up
        assert "unknown sensor" not in res.stderr and "no Zenoh router reachable" in res.stderr, (verb, res.stderr)
    res = cli.run("echo", "sensor/sonar", timeout=30)
    assert (
        res.returncode == 2 and "unknown sensor 'sonar'; known: camera, photosensor, rfid, thermal, touch" in res.stderr
    ), res.stderr
