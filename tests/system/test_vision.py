"""The whole robot in ``--sim`` with OpenCVCamera on a video of scikit-image's images
(tests/vision.py): the camera sees the astronaut's face appear and go, and Mini, bored
with nobody else around, starts ``play`` when the face appears."""

from __future__ import annotations

import copy
import json

from minibus.config.runtime import REPO_ROOT, read_yaml
from minibus.record.recording import open_recording
from tests.vision import FACE_FRAMES, PLAN, write_video  # skips without the vision extra

ROBOT = read_yaml(REPO_ROOT / "config" / "robot.yaml")
CAMERA = {"hits": 2, "window": 3, "stale_after": 3.0}


def robot_with_camera(video) -> dict:
    """The default robot, bored and nothing else, no simulated user, the camera's mock
    swapped for OpenCVCamera on ``video``; it runs the model ``minibus train`` makes."""
    raw = copy.deepcopy(ROBOT)
    for p in raw["processes"]:
        if p["deficit"] != "boredom":
            p["rate"] = 0.0
    for s in raw["services"]:
        if s["name"] == "simuser":
            s["enabled"] = False
        if s["name"] == "homeostasis":
            s["params"] = {"initial": {"boredom": 60, "hunger": 0, "thirst": 0, "fatigue": 0}}
        if s["name"] == "camera":
            s["params"] = {
                "device": "camera",
                "adapter": "hardware_adapters.real.camera:OpenCVCamera",
                "adapter_params": {"source": str(video), **CAMERA},
            }
    return raw


def test_mini_plays_when_the_camera_sees_a_face_and_sees_nobody_when_it_is_gone(cli_factory, tmp_path):
    video = write_video(tmp_path / "visit.avi", PLAN)
    cli = cli_factory(robot_with_camera(video))
    summary_path, recording, model = tmp_path / "summary.json", tmp_path / "run.mcap", tmp_path / "model.npz"
    trained = cli.run("train", "--out", str(model), timeout=300)
    assert trained.returncode == 0, trained.stderr[-3000:]
    res = cli.run(
        "up",
        "--sim",
        "--steps",
        "24",
        "--seed",
        "3",
        "--model",
        str(model),
        "--summary-json",
        str(summary_path),
        "--record",
        str(recording),
        "--state",
        str(tmp_path / "state"),
        timeout=300,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    seen = [
        (m.step, m.json()["user_present"], m.json()["user_id"])
        for m in open_recording(recording).messages()
        if m.key.endswith("/sensor/camera")
    ]
    first, last = FACE_FRAMES[0], FACE_FRAMES[-1]
    # frame n is step n: on with the second face frame, nobody 3 s after the last one
    assert seen == [(first + 1, True, None), (last + 3, False, None)], seen
    summary = json.loads(summary_path.read_text())
    assert [o["step"] for o in summary["onsets"] if o["stimulus"] == "user"] == [first + 1], summary["onsets"]
    plays = [step for step, action in summary["starts"] if action == "play"]
    assert plays and plays[0] == first + 1, summary["starts"]
    running = summary["running"]
    assert set(running[: first + 1]) == {"idle"} and running[first + 1] == "play", running
    assert running[-1] == "idle", running  # nobody to play with any more
