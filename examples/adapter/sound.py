"""A sound-level meter: a new device kind, ``microphone``, mock and real behind one interface.

The robot config adds the kind (``devices: {microphone: {sense: level}}``), so its
readings are ``LightReading`` levels, 0 (silent) .. 1 (loud), on ``sensor/microphone``,
published by a ``services.sensors:SensorService`` that names the adapter. Both adapters
implement :meth:`SoundLevelSensor.level`; ``poll(t)`` reports a level when it moved by
more than ``min_delta`` since the last one reported (the first is always reported).
``SignalSoundLevel`` (mock) generates a square wave: ``loud`` for the first half of each
``period`` seconds, ``quiet`` for the rest. ``FileSoundLevel`` (real) reads a file holding
one number in dB (e.g. written by a ``sox``/``arecord`` pipeline) and maps
``floor_db``..``ceiling_db`` onto 0..1. A missing file at ``open()`` is a ConfigError
naming it; an unreadable or garbled file later is a counted failure and no reading.
"""

from __future__ import annotations

from pathlib import Path
from typing import ClassVar

from pydantic import BaseModel, ConfigDict, Field

from hardware_adapters.base import SensorAdapter
from minibus.bus.schemas import LightReading
from minibus.errors import ConfigError


class SoundLevelSensor(SensorAdapter):
    """What both sound-level adapters share: the kind, the reading and the change filter."""

    kind: ClassVar[str] = "microphone"
    model: ClassVar[type[LightReading]] = LightReading  # the reading of the `level` sense

    def __init__(self, params=None, *, log=None) -> None:
        super().__init__(params, log=log)
        self.last: float | None = None

    def level(self, t: float) -> float | None:
        """The sound level at ``t``, 0..1, or ``None`` when it cannot be read."""
        raise NotImplementedError

    def poll(self, t: float) -> LightReading | None:
        level = self.level(t)
        if level is None:
            return None
        level = min(1.0, max(0.0, level))
        if self.last is not None and abs(level - self.last) <= getattr(self.params, "min_delta", 0.0):
            return None
        self.last = level
        return LightReading(level=level, t=t)


class SignalParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    period: float = Field(10.0, gt=0, description="seconds of one loud-then-quiet cycle")
    loud: float = Field(0.8, ge=0, le=1, description="the level of the first half of a cycle")
    quiet: float = Field(0.1, ge=0, le=1, description="the level of the second half")


class SignalSoundLevel(SoundLevelSensor):
    """Mock: a square wave of sound levels, a function of the step's time only."""

    Params = SignalParams

    def level(self, t: float) -> float:
        p = self.params
        return p.loud if (t % p.period) < p.period / 2 else p.quiet


class FileParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    path: str = Field(description="a file holding one number, the sound level in dB")
    floor_db: float = Field(30.0, description="dB that read as level 0 (silence)")
    ceiling_db: float = Field(90.0, description="dB that read as level 1 (loud)")
    min_delta: float = Field(0.02, ge=0, le=1, description="smallest level change reported")


class FileSoundLevel(SoundLevelSensor):
    """Real: the dB figure a sound-level pipeline keeps writing into ``path``."""

    Params = FileParams

    def __init__(self, params=None, *, log=None) -> None:
        super().__init__(params, log=log)
        if self.params.ceiling_db <= self.params.floor_db:
            raise ConfigError(f"{type(self).__name__}: invalid adapter_params: ceiling_db must exceed floor_db")
        self.path = Path(self.params.path)

    def open(self) -> None:
        if not self.path.exists():
            raise ConfigError(f"sound level meter: no device at {self.path} (check the adapter's `path` param)")

    def level(self, t: float) -> float | None:
        try:
            text = self.path.read_text()
        except OSError as exc:
            self.failed("sensor_read_failed", path=str(self.path), reason=exc.strerror or str(exc))
            return None
        try:
            db = float(text.strip())
        except ValueError:
            self.failed("sensor_read_failed", path=str(self.path), reason="not a number", text=text[:40])
            return None
        if db != db or db in (float("inf"), float("-inf")):
            self.failed("sensor_read_failed", path=str(self.path), reason="not a finite number", text=text[:40])
            return None
        self.ok()
        p = self.params
        return (db - p.floor_db) / (p.ceiling_db - p.floor_db)
