"""``minibus doctor`` names each device of the config in one line and exits 1 when one
is missing; ``minibus up`` refuses to start with a missing device unless ``--degraded``."""

from __future__ import annotations

import copy

from minibus.config.runtime import REPO_ROOT, read_yaml

ROBOT = read_yaml(REPO_ROOT / "config" / "robot.yaml")


def robot_with_rfid_at(path) -> dict:
    raw = copy.deepcopy(ROBOT)
    for s in raw["services"]:
        if s["name"] == "rfid":
            s["params"] = {
                "device": "rfid",
                "adapter": "hardware_adapters.real.rfid:SerialRfid",
                "adapter_params": {"path": str(path), "tags": {"0A1B2C3D4E": "broccoli"}},
            }
    return raw


def test_doctor_names_the_missing_device_and_up_refuses_without_it(cli_factory, tmp_path):
    missing = tmp_path / "ttyUSB0"
    cli = cli_factory(robot_with_rfid_at(missing))
    res = cli.run("doctor")
    assert res.returncode == 1, (res.stdout, res.stderr)
    lines = dict(line.split(None, 1) for line in res.stdout.splitlines() if not line.startswith("minibus"))
    assert lines["rfid"].startswith("missing") and str(missing) in lines["rfid"], res.stdout
    assert all(v.startswith("mock") for k, v in lines.items() if k != "rfid"), res.stdout
    assert "1 of 8 devices failed: rfid" in res.stdout
    up = cli.run("up", "--sim", "--steps", "3", timeout=120)
    assert up.returncode == 2 and "a device failed its check: rfid missing" in up.stderr, up.stderr
    assert "up with" not in up.stderr  # nothing started
    missing.write_text("")  # the device is there (a file stands for the port)
    assert cli.run("doctor").returncode == 0
    up = cli.run("up", "--sim", "--steps", "3", timeout=120)
    assert up.returncode == 0, up.stderr[-2000:]


def test_up_degraded_starts_without_the_missing_device(cli_factory, tmp_path):
    cli = cli_factory(robot_with_rfid_at(tmp_path / "ttyUSB0"))
    up = cli.run("up", "--sim", "--steps", "3", "--degraded", timeout=120)
    assert "a device failed its check" not in up.stderr and "up with" in up.stderr, up.stderr[-2000:]
