"""OpenCVCamera on videos of the images scikit-image ships (tests/vision.py): presence
goes on and off at the right frames, stepped or on its thread, and a camera that stops
giving frames is counted, retried and recovers."""

from __future__ import annotations

import inspect
import time

import pytest

from hardware_adapters.real.camera import OpenCVCamera
from minibus.bus.schemas import CameraReading
from minibus.errors import ConfigError
from minibus.testing import poll_until
from tests.vision import FACE_FRAMES, PLAN, frames, write_video  # skips without the vision extra


async def poll(camera: OpenCVCamera, t: float) -> list[CameraReading]:
    """What the sensor service does on a step: poll until nothing, awaiting an async answer."""
    out = []
    while True:
        reading = camera.poll(t)
        if inspect.isawaitable(reading):
            reading = await reading
        if reading is None:
            return out
        out.append(reading)


def test_the_cascade_finds_the_astronaut_and_nobody_else(tmp_path):
    camera = OpenCVCamera({"source": str(write_video(tmp_path / "v.avi", [("blank", 1)]))})
    camera.open()
    try:
        seen = {name: camera.has_face(frame) for name, frame in frames().items()}
    finally:
        camera.close()
    assert seen == {"face": True, "photographer": False, "blank": False}


async def test_a_stepped_video_turns_presence_on_after_k_of_n_and_off_after_stale_after(tmp_path):
    video = write_video(tmp_path / "v.avi", PLAN)
    camera = OpenCVCamera({"source": str(video), "hits": 2, "window": 3, "stale_after": 3.0})
    camera.open()
    try:
        changes = {}
        for step in range(24):  # four steps past the video's end
            for reading in await poll(camera, float(step)):
                changes[step] = reading.user_present
                assert reading.user_id is None and reading.t == float(step)
    finally:
        camera.close()
    first, last = FACE_FRAMES[0], FACE_FRAMES[-1]
    # on with the second face frame (2 of the last 3), off 3 s after the last face
    assert changes == {first + 1: True, last + 3: False}
    assert camera.frames_read == sum(n for _, n in PLAN) and camera.ended and camera.failures == 0


async def test_a_stepped_video_is_the_same_run_twice(tmp_path):
    video = write_video(tmp_path / "v.avi", PLAN)
    runs = []
    for _ in range(2):
        camera = OpenCVCamera({"source": str(video), "hits": 1, "window": 1, "stale_after": 1.0})
        camera.open()
        runs.append([(s, r.user_present) for s in range(20) for r in await poll(camera, float(s))])
        camera.close()
    assert runs[0] == runs[1] == [(FACE_FRAMES[0], True), (FACE_FRAMES[-1] + 1, False)]


def test_an_unstepped_source_is_read_on_a_thread_and_poll_never_waits(tmp_path):
    video = write_video(tmp_path / "v.avi", PLAN)
    camera = OpenCVCamera(
        {"source": str(video), "stepped": False, "fps": 30, "hits": 2, "window": 3, "stale_after": 0.5}
    )
    camera.open()
    seen: list[bool] = []
    try:

        def watch() -> bool:
            reading = camera.poll(time.monotonic())
            assert not inspect.isawaitable(reading)
            if reading is not None:
                seen.append(reading.user_present)
            return seen == [True, False]

        poll_until(watch, 60, "presence on, then off after the video's faces", interval=0.02)
        poll_until(lambda: camera.ended, 60, "the thread reading the video to its end")
    finally:
        camera.close()
    assert camera.frames_read == sum(n for _, n in PLAN) and camera._thread is None


class Unplugged:
    """A capture whose camera was pulled out: no frame, ever."""

    def read(self):
        return False, None

    def release(self) -> None:
        pass


class Replugged:
    def __init__(self, frame) -> None:
        self.frame = frame

    def read(self):
        return True, self.frame

    def set(self, *_):
        return True

    def release(self) -> None:
        pass


async def test_an_unplugged_camera_is_counted_retried_and_recovers(tmp_path, monkeypatch):
    camera = OpenCVCamera(
        {
            "source": str(write_video(tmp_path / "v.avi", [("face", 1)])),
            "hits": 1,
            "window": 1,
            "stale_after": 2.0,
            "retry_after": 0.01,
        }
    )
    camera.open()
    camera.cap.release()
    camera.is_file, camera.cap = False, Unplugged()  # a camera, not a file: a missing frame is a failure
    opens = []
    monkeypatch.setattr(camera, "_capture", lambda: opens.append(1) or None)
    step = 0
    assert await poll(camera, step) == [] and camera.failures == 1 and camera.cap is None
    poll_until(lambda: time.monotonic() >= camera._retry_at, 5, "the retry delay")
    step += 1
    assert await poll(camera, step) == [] and camera.failures == 2 and opens == [1]  # re-opened, in vain
    face = frames()["face"]
    monkeypatch.setattr(camera, "_capture", lambda: Replugged(face))
    poll_until(lambda: time.monotonic() >= camera._retry_at, 5, "the retry delay")
    step += 1
    assert [r.user_present for r in await poll(camera, step)] == [True]
    assert camera.failures == 2 and camera.frames_read == 1
    camera.close()


def test_a_missing_source_or_bad_params_are_config_errors(tmp_path):
    with pytest.raises(ConfigError, match="no video file at .*nothing.avi"):
        OpenCVCamera({"source": str(tmp_path / "nothing.avi")}).open()
    with pytest.raises(ConfigError, match="cannot open camera 63"):
        OpenCVCamera({"source": 63}).open()
    with pytest.raises(ConfigError, match="source") as refused:  # cv2.VideoCapture(-1) segfaults
        OpenCVCamera({"source": -1})
    assert "\n" not in str(refused.value) and "greater than or equal to 0" in str(refused.value)
    with pytest.raises(ConfigError, match="hits .* must not exceed window"):
        OpenCVCamera({"hits": 4, "window": 3})
    with pytest.raises(ConfigError, match="cannot load the face cascade"):
        OpenCVCamera(
            {"source": str(write_video(tmp_path / "v.avi", [("blank", 1)])), "cascade": str(tmp_path / "none.xml")}
        ).open()


def test_the_sensor_service_counts_its_adapters_failures_in_its_health(tmp_path):
    from minibus.testing import build_service
    from services.sensors import SensorService

    video = write_video(tmp_path / "v.avi", [("blank", 1)])
    service = build_service(
        SensorService,
        params={
            "device": "camera",
            "adapter": "hardware_adapters.real.camera:OpenCVCamera",
            "adapter_params": {"source": str(video)},
        },
    )
    assert service.health().errors == 0
    service.adapter.failures = 3  # a camera that stopped giving frames, three times
    assert service.health().errors == 3  # `minibus list` shows them in its `errors` column
