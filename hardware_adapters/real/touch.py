"""Touch from a Linux evdev device (``/dev/input/eventN``), read as ``struct input_event``.

Each event is ``struct.Struct("llHHi")``: seconds, microseconds, type, code, value
(24 bytes on 64-bit Linux). Two kinds of touch, mapped by params:

- ``keys: {code: gesture}``: an ``EV_KEY`` press (value 1) of that code is one touch of
  intensity ``scale`` (e.g. ``{330: caress}`` for ``BTN_TOUCH``, a capacitive pad);
- ``axes: {code: gesture}``: an ``EV_ABS`` axis (e.g. ``24``, ``ABS_PRESSURE``): a touch
  starts when the value reaches ``threshold`` and is reported when it drops below it
  again, with intensity ``peak value * scale`` (a firm press reads as a hit if mapped so).

Intensities are clamped to 100. Other events (``EV_SYN``, unmapped codes, key
release/repeat) are ignored. Every touch is reported, one per poll, in order.
"""

from __future__ import annotations

import collections
import struct
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from hardware_adapters.base import SensorAdapter
from hardware_adapters.real._io import Reader
from minibus.bus.schemas import Name, TouchReading

EVENT = struct.Struct("llHHi")
EV_SYN, EV_KEY, EV_ABS = 0x00, 0x01, 0x03

Gesture = Literal["caress", "hit"]


class EvdevTouchParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    path: str = Field(description="evdev device, e.g. /dev/input/event3")
    keys: dict[int, Gesture] = Field(default_factory=dict, description="EV_KEY code -> gesture")
    axes: dict[int, Gesture] = Field(default_factory=dict, description="EV_ABS code -> gesture")
    scale: float = Field(1.0, gt=0, description="intensity per unit of value")
    threshold: int = Field(1, ge=1, description="axis value at which a touch starts")
    user_id: Name | None = Field(None, description="who touches, if known")

    @model_validator(mode="after")
    def _mapped(self):
        if not self.keys and not self.axes:
            raise ValueError("map at least one code in `keys` or `axes`")
        return self


class EvdevTouch(SensorAdapter):
    """Turns evdev key presses and pressure strokes into caress/hit touches."""

    Params = EvdevTouchParams
    kind = "touch"

    def __init__(self, params=None, *, log=None) -> None:
        super().__init__(params, log=log)
        self.reader = Reader(self.params.path, "touch (evdev)")
        self._buf = b""
        self._peaks: dict[int, int] = {}  # axis code -> peak value of the stroke in progress
        self._touches: collections.deque[tuple[Gesture, float]] = collections.deque()

    def open(self) -> None:
        self.reader.open()

    def close(self) -> None:
        self.reader.close()

    def poll(self, t: float) -> TouchReading | None:
        try:
            self._buf += self.reader.read()
        except OSError as exc:
            self.failed("sensor_read_failed", path=str(self.reader.path), reason=exc.strerror or str(exc))
        else:
            self.ok()
        n = len(self._buf) // EVENT.size
        for _sec, _usec, type_, code, value in EVENT.iter_unpack(self._buf[: n * EVENT.size]):
            self._event(type_, code, value)
        self._buf = self._buf[n * EVENT.size :]
        if not self._touches:
            return None
        gesture, intensity = self._touches.popleft()
        return TouchReading(gesture=gesture, intensity=intensity, user_id=self.params.user_id, t=t)

    def _event(self, type_: int, code: int, value: int) -> None:
        p = self.params
        if type_ == EV_KEY and code in p.keys and value == 1:
            self._touch(p.keys[code], value)
        elif type_ == EV_ABS and code in p.axes:
            if value >= p.threshold:
                self._peaks[code] = max(self._peaks.get(code, 0), value)
            elif code in self._peaks:
                self._touch(p.axes[code], self._peaks.pop(code))

    def _touch(self, gesture: Gesture, value: int) -> None:
        intensity = min(100.0, value * self.params.scale)
        if intensity > 0:
            self._touches.append((gesture, intensity))
