"""Photosensor from an IIO sysfs channel (e.g. ``/sys/bus/iio/devices/iio:device0/in_illuminance_raw``).

The file holds one integer; the level is ``raw / max_raw`` clamped to 0..1 (a raw value
above ``max_raw`` reads as 1). A level is reported when it differs from the last one
reported by more than ``min_delta`` (the first successful read is always reported).
"""

from __future__ import annotations

from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field

from hardware_adapters.base import SensorAdapter
from hardware_adapters.real._io import require
from minibus.bus.schemas import LightReading


class IioPhotosensorParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    path: str = Field(description="sysfs file holding the raw integer reading")
    max_raw: int = Field(gt=0, description="raw value that means full brightness (level 1)")
    min_delta: float = Field(0.0, ge=0, le=1, description="smallest level change reported")


class IioPhotosensor(SensorAdapter):
    """Reads a light level from an IIO sysfs file on each poll."""

    Params = IioPhotosensorParams
    kind = "photosensor"

    def __init__(self, params=None, *, log=None) -> None:
        super().__init__(params, log=log)
        self.path = Path(self.params.path)
        self.last: float | None = None

    def open(self) -> None:
        require(self.path, "photosensor (IIO)")

    def poll(self, t: float) -> LightReading | None:
        try:
            text = self.path.read_text()
        except OSError as exc:
            self.failed("sensor_read_failed", path=str(self.path), reason=exc.strerror or str(exc))
            return None
        try:
            raw = int(text.strip())
            if raw < 0:
                raise ValueError("negative")
        except ValueError:
            self.failed("sensor_read_failed", path=str(self.path), reason="not a non-negative integer", text=text[:40])
            return None
        self.ok()
        level = min(1.0, raw / self.params.max_raw)
        if self.last is not None and abs(level - self.last) <= self.params.min_delta:
            return None
        self.last = level
        return LightReading(level=level, t=t)
