"""Camera presence from a JSON-lines feed written by an external face detector.

A camera whose faces Minibus finds itself is :class:`OpenCVCamera` (the ``vision`` extra,
:mod:`hardware_adapters.real.opencv_camera`, importable from here too). For another
detector or a recogniser, that program appends one JSON object per line to a file or
FIFO whenever what it sees changes::

    {"present": true, "user_id": "ana"}
    {"present": false}

``user_id`` is optional (``null`` or missing: someone unrecognised). A line that is not
such an object is skipped with a ``sensor_read_failed`` warning. With ``stale_after``
set, a feed silent for that many seconds (of poll time) while a user is present counts
as "nobody" (the detector died). Reports a change of (present, user_id); nothing until
the first line.
"""

from __future__ import annotations

import json

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from hardware_adapters.base import SensorAdapter
from hardware_adapters.real._io import LineReader
from hardware_adapters.real.opencv_camera import OpenCVCamera  # noqa: F401 - its config path
from minibus.bus.schemas import CameraReading

__all__ = ["FaceFeedCamera", "OpenCVCamera"]


class FaceFeedCameraParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    path: str = Field(description="JSON-lines file or FIFO the face detector writes")
    stale_after: float | None = Field(None, gt=0, description="seconds of silence before a present user is gone")


class FaceFeedCamera(SensorAdapter):
    """Follows a face detector's JSON-lines feed, without blocking."""

    Params = FaceFeedCameraParams
    kind = "camera"

    def __init__(self, params=None, *, log=None) -> None:
        super().__init__(params, log=log)
        self.reader = LineReader(self.params.path, "camera feed")
        self.current: tuple[bool, str | None] | None = None
        self.reported: tuple[bool, str | None] | None = None
        self.heard_at = 0.0

    def open(self) -> None:
        self.reader.open()

    def close(self) -> None:
        self.reader.close()

    def poll(self, t: float) -> CameraReading | None:
        try:
            lines = self.reader.lines()
        except OSError as exc:
            self.failed("sensor_read_failed", path=str(self.reader.path), reason=exc.strerror or str(exc))
            return None
        for line in lines:
            try:
                obj = json.loads(line)
                present = obj["present"] if "present" in obj else obj["user_present"]
                if not isinstance(present, bool):
                    raise TypeError("present is not a boolean")
                reading = CameraReading(user_present=present, user_id=obj.get("user_id") if present else None)
            except (ValueError, TypeError, KeyError, AttributeError, ValidationError) as exc:
                self.failed(
                    "sensor_read_failed",
                    path=str(self.reader.path),
                    reason="invalid feed line",
                    line=line[:80],
                    error=str(exc).splitlines()[0][:120],
                )
                continue
            self.ok()
            self.current, self.heard_at = (reading.user_present, reading.user_id), t
        if (
            self.current is not None
            and self.current[0]
            and self.params.stale_after is not None
            and t - self.heard_at > self.params.stale_after
        ):
            self.log.warning("camera_feed_stale", path=str(self.reader.path), silent_for=t - self.heard_at)
            self.current = (False, None)
        if self.current is None or self.current == self.reported:
            return None
        self.reported = self.current
        return CameraReading(user_present=self.current[0], user_id=self.current[1], t=t)
