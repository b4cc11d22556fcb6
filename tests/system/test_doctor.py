"""``minibus doctor`` names each device of the config in one line and exits 1 when one
is missing; ``minibus up`` refuses to start with a missing device unless ``--degraded``."""

from __future__ import annotations

import copy
import json
import signal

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
    assert len(up.stderr.strip().splitlines()) == 1, up.stderr  # one line
    assert "up with" not in up.stderr  # nothing started
    missing.write_text("")  # the device is there (a file stands for the port)
    assert cli.run("doctor").returncode == 0
    up = cli.run("up", "--sim", "--steps", "3", timeout=120)
    assert up.returncode == 0, up.stderr[-2000:]


def with_missing_camera(raw: dict, path) -> dict:
    for s in raw["services"]:
        if s["name"] == "camera":
            s["params"] = {
                "device": "camera",
                "adapter": "hardware_adapters.real.camera:OpenCVCamera",
                "adapter_params": {"source": str(path)},
            }
    return raw


def test_up_degraded_runs_the_robot_without_the_missing_devices(cli_factory, tmp_path):
    port, video = tmp_path / "ttyUSB9", tmp_path / "no-such-camera.mp4"
    cli = cli_factory(with_missing_camera(robot_with_rfid_at(port), video))
    summary = tmp_path / "summary.json"
    up = cli.run("up", "--sim", "--steps", "10", "--degraded", "--summary-json", str(summary), timeout=120)
    assert up.returncode == 0, up.stderr[-3000:]
    err = up.stderr
    assert "a device failed its check" not in err and "cannot run" not in err, err[-3000:]
    # the missing devices named once before the start, and by their services
    assert "--degraded: starting without rfid, camera" in err and str(port) in err and str(video) in err, err
    assert err.count("device_missing") == 2, err
    assert "minibus: 10 steps" in err and "well-being" in err, err  # the run's summary
    result = json.loads(summary.read_text())
    assert result["steps"] == 10 and sum(result["decisions"].values()) == 10, result  # the others decided


def test_a_degraded_device_service_says_so_in_list(cli_factory, tmp_path):
    cli = cli_factory(robot_with_rfid_at(tmp_path / "ttyUSB9"))
    sup = cli.up("--tick", "0.1", "--degraded")
    rows = cli.wait_for(
        lambda: (s := cli.services()) and s.get("rfid", {}).get("state") == "degraded" and s, 30, "rfid degraded"
    )
    assert rows["rfid"]["pid"] is not None and rows["photosensor"]["state"] == "running", rows
    assert sup.poll() is None
    sup.send_signal(signal.SIGINT)
    cli.finish(sup, timeout=30)
    assert sup.returncode == 0
