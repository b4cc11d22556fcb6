"""Camera presence from OpenCV: frames from a camera, video file or stream, faces found here.

``source`` is a camera index (or ``/dev/videoN``), a video file or a stream URL
(``cv2.VideoCapture``). Each frame goes through OpenCV's Haar face cascade (shipped in
``cv2.data.haarcascades`` by opencv-python-headless 4.x; nothing is downloaded). Someone
is present once ``hits`` of the last ``window`` frames had a face, and gone once no face
was seen for ``stale_after`` seconds of poll time (changes only; ``user_id`` is ``None``:
someone). A stepped source (a video file by default) advances one frame per poll time,
read on a worker thread that ``poll`` awaits, so a ``--sim`` run is deterministic; at its
end (unless ``loop``) no more faces come. Any other source is read on a thread at
``fps`` frames a second at most; ``poll`` takes what it found and never waits. A camera
that cannot be opened at ``open()`` is a ConfigError; one that stops giving frames is
counted in ``failures`` (logged once), re-opened every ``retry_after`` seconds, and
reports nobody after ``stale_after``. OpenCV is the ``vision`` extra.
"""

from __future__ import annotations

import asyncio
import threading
import time
from collections import deque
from pathlib import Path
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, model_validator

from hardware_adapters.base import SensorAdapter
from minibus.bus.schemas import CameraReading
from minibus.errors import ConfigError


def import_cv2() -> Any:
    """The ``cv2`` module, or a ConfigError saying how to install it."""
    try:
        import cv2
    except ImportError:
        raise ConfigError(
            "camera: OpenCVCamera needs OpenCV: pip install -e '.[vision]' (opencv-python-headless<5)"
        ) from None
    return cv2


def cascade_path(cv2: Any, cascade: str) -> Path:
    """A cascade file: a path as given, or a name in OpenCV's own ``cv2.data.haarcascades``."""
    if "/" in cascade:
        return Path(cascade)
    base = getattr(getattr(cv2, "data", None), "haarcascades", None)
    if not base:
        raise ConfigError(
            "camera: this OpenCV ships no Haar cascades (cv2.data.haarcascades; "
            "OpenCV 5 dropped them): install opencv-python-headless<5 or give `cascade` a path"
        )
    return Path(base) / cascade


class OpenCVCameraParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    # a negative index is refused here: cv2.VideoCapture(-1) segfaults on some builds
    source: Annotated[int, Field(ge=0)] | str = Field(
        0, description="camera index (0 or more), /dev/videoN, video file or stream URL"
    )
    stepped: bool | None = Field(None, description="one frame per poll time (default: for a video file)")
    loop: bool = Field(False, description="a video file starts over at its end")
    fps: float = Field(5.0, gt=0, le=60, description="frames a second read from an unstepped source, at most")
    hits: int = Field(2, ge=1, description="faces in the last `window` frames that make someone present")
    window: int = Field(3, ge=1, description="frames the presence is decided on")
    stale_after: float = Field(3.0, gt=0, description="seconds (poll time) without a face before the user is gone")
    retry_after: float = Field(2.0, gt=0, description="seconds between re-opens of a camera that failed")
    cascade: str = Field(
        "haarcascade_frontalface_default.xml", description="a cascade in cv2.data.haarcascades, or a path to one"
    )
    scale_factor: float = Field(1.1, gt=1.0, description="detectMultiScale's scaleFactor")
    min_neighbors: int = Field(5, ge=0, description="detectMultiScale's minNeighbors")
    min_size: int = Field(40, ge=8, description="pixels, the smallest face looked for")
    max_width: int = Field(640, ge=64, description="frames wider than this are scaled down before detection")

    @model_validator(mode="after")
    def _hits_fit(self) -> OpenCVCameraParams:
        if self.hits > self.window:
            raise ValueError(f"hits ({self.hits}) must not exceed window ({self.window})")
        return self


class OpenCVCamera(SensorAdapter):
    """Finds faces in a camera's frames with OpenCV's Haar cascade; reports presence."""

    Params = OpenCVCameraParams
    kind = "camera"

    def __init__(self, params=None, *, log=None) -> None:
        super().__init__(params, log=log)
        p = self.params
        src = p.source
        self.index: int | None = int(src) if isinstance(src, int) or str(src).isdigit() else None
        self.is_file = self.index is None and "://" not in str(src) and not str(src).startswith("/dev/")
        self.stepped = self.is_file if p.stepped is None else p.stepped
        self.where = f"camera {self.index} (/dev/video{self.index})" if self.index is not None else str(src)
        self.cv2: Any = None
        self.detector: Any = None
        self.cap: Any = None
        self.frames: deque[bool] = deque(maxlen=p.window)  # face or not, the last `window` frames
        self.present = False
        self.reported = False  # nothing to report until someone appears
        self.face_at: float | None = None  # poll time of the last face
        self.frames_read = 0
        self.ended = False
        self._retry_at = 0.0
        self._stepped_t: float | None = None
        self._io = threading.Lock()  # the capture: one reader at a time, never released mid-read
        self._found: deque[bool] = deque(maxlen=max(64, 4 * p.window))  # the thread's results, not yet polled
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # -- lifecycle ------------------------------------------------------------------------
    def open(self) -> None:
        self.cv2 = cv2 = import_cv2()
        path = cascade_path(cv2, self.params.cascade)
        self.detector = cv2.CascadeClassifier(str(path))
        if self.detector.empty():
            raise ConfigError(f"camera: cannot load the face cascade {path}")
        if self.is_file and not Path(str(self.params.source)).is_file():
            raise ConfigError(f"camera: no video file at {self.params.source} (check the adapter's `source` param)")
        self.cap = self._capture()
        if self.cap is None:
            raise ConfigError(
                f"camera: cannot open {self.where} (check the adapter's `source` param "
                "and that the user may read the device: docs/hardware.md)"
            )
        if not self.stepped:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name=f"camera:{self.where}", daemon=True)
            self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        with self._io:
            if self.cap is not None:
                self.cap.release()
                self.cap = None

    # -- readings -------------------------------------------------------------------------
    def poll(self, t: float):
        if self.stepped:
            if self._stepped_t != t:  # a new step: its frame, read on a worker thread
                self._stepped_t = t
                return self._step(t)
            return self._report(t)
        found = []
        while self._found:
            found.append(self._found.popleft())
        self._see(found, t)
        return self._report(t)

    async def _step(self, t: float) -> CameraReading | None:
        face = await asyncio.to_thread(self._read)
        self._see([] if face is None else [face], t)
        return self._report(t)

    def _see(self, faces: list[bool], t: float) -> None:
        """Take the frames seen since the last poll into the presence, at poll time ``t``."""
        for face in faces:
            self.frames.append(face)
            if face:
                self.face_at = t
            if not self.present and sum(self.frames) >= self.params.hits:
                self.present = True
        if self.present and (self.face_at is None or t - self.face_at >= self.params.stale_after):
            self.present = False
            self.frames.clear()

    def _report(self, t: float) -> CameraReading | None:
        if self.present == self.reported:
            return None
        self.reported = self.present
        return CameraReading(user_present=self.present, user_id=None, t=t)

    # -- the device (a worker thread) -------------------------------------------------------
    def _capture(self) -> Any:
        cv2 = self.cv2
        cap = cv2.VideoCapture(self.index if self.index is not None else str(self.params.source))
        if not cap.isOpened():
            cap.release()
            return None
        if self.index is not None:
            cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)  # the newest frame, not one queued seconds ago
        return cap

    def _read(self) -> bool | None:
        """Read and look at one frame: whether it has a face; ``None`` without a frame."""
        with self._io:
            if self.cap is None:
                if self._stop.is_set() or time.monotonic() < self._retry_at:
                    return None
                self.cap = self._capture()
                if self.cap is None:
                    self._retry_at = time.monotonic() + self.params.retry_after
                    self.failed("sensor_read_failed", path=self.where, reason="cannot open the camera")
                    return None
            ok, frame = self.cap.read()
            if not ok and self.is_file and self.params.loop:
                self.cap.set(self.cv2.CAP_PROP_POS_FRAMES, 0)
                ok, frame = self.cap.read()
            if not ok or frame is None:
                if self.is_file:  # the end of the video: no more faces
                    if not self.ended:
                        self.ended = True
                        self.log.info("camera_video_ended", path=self.where, frames=self.frames_read)
                    return None
                self.cap.release()
                self.cap = None
                self._retry_at = time.monotonic() + self.params.retry_after
                self.failed("sensor_read_failed", path=self.where, reason="no frame (camera unplugged?)")
                return None
        self.frames_read += 1
        self.ok()
        return self.has_face(frame)

    def has_face(self, frame: Any) -> bool:
        """Whether the Haar cascade finds a face in ``frame`` (BGR or grey)."""
        cv2, p = self.cv2, self.params
        grey = frame if frame.ndim == 2 else cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
        if grey.shape[1] > p.max_width:
            scale = p.max_width / grey.shape[1]
            grey = cv2.resize(grey, (p.max_width, max(1, round(grey.shape[0] * scale))), interpolation=cv2.INTER_AREA)
        grey = cv2.equalizeHist(grey)
        faces = self.detector.detectMultiScale(
            grey, scaleFactor=p.scale_factor, minNeighbors=p.min_neighbors, minSize=(p.min_size, p.min_size)
        )
        return len(faces) > 0

    def _run(self) -> None:
        period, next_at = 1.0 / self.params.fps, time.monotonic()
        while not self._stop.is_set():
            try:
                face = self._read()
            except Exception:  # noqa: BLE001 - the thread must outlive a bad frame or driver error
                self.failed("sensor_read_failed", path=self.where, reason="frame could not be read")
                face = None
            if face is not None:
                self._found.append(face)
            next_at = max(next_at + period, time.monotonic())
            self._stop.wait(next_at - time.monotonic())
