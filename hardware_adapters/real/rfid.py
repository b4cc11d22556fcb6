"""RFID reader on a serial line: a tty (``/dev/ttyUSB0``, opened by pyserial at
``baudrate``), or a FIFO or file in tests.

The reader writes one tag id per line (the STX/ETX framing bytes of common 125 kHz
readers are stripped); ``tags`` maps raw ids (case-insensitive) to tag names, e.g.
``{"0A1B2C3D4E": broccoli}``. A line equal to ``removed`` means the tag was taken away;
with ``absent_after`` set, a tag that has not been re-sent for that many seconds (of
poll time) counts as taken away too (readers that repeat the id while a tag is there).
Unknown ids are ignored with an ``rfid_unknown_tag`` warning, or reported as they are
with ``unknown: raw``. Reports the tag when it changes; nothing until a first tag.
"""

from __future__ import annotations

import re
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from hardware_adapters.base import SensorAdapter
from hardware_adapters.real._io import LineReader
from minibus.bus.schemas import RfidReading

_TAG = re.compile(r"^[A-Za-z0-9_\-]{1,64}$")


class SerialRfidParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    path: str = Field(description="tty, FIFO or file the reader writes lines to")
    baudrate: int = Field(9600, gt=0, description="speed of a serial tty (8N1)")
    tags: dict[str, str] = Field(default_factory=dict, description="raw tag id -> tag name")
    removed: str = Field("-", description="a line meaning: the tag was taken away")
    absent_after: float | None = Field(None, gt=0, description="seconds without the id before it counts as gone")
    unknown: Literal["ignore", "raw"] = "ignore"


class SerialRfid(SensorAdapter):
    """Reads tag ids from a serial-like character stream, without blocking."""

    Params = SerialRfidParams
    kind = "rfid"

    def __init__(self, params=None, *, log=None) -> None:
        super().__init__(params, log=log)
        self.tags = {raw.upper(): name for raw, name in self.params.tags.items()}
        self.reader = LineReader(self.params.path, "rfid reader", self.params.baudrate)
        self.current: str | None = None
        self.reported: str | None = None
        self.seen_at = 0.0
        self._unknown: set[str] = set()

    def open(self) -> None:
        self.reader.open()

    def close(self) -> None:
        self.reader.close()

    def poll(self, t: float) -> RfidReading | None:
        try:
            lines = self.reader.lines()
        except OSError as exc:
            self.failed("sensor_read_failed", path=str(self.reader.path), reason=exc.strerror or str(exc))
            return None
        self.ok()
        for line in lines:
            if line == self.params.removed:
                self.current = None
                continue
            name = self._name(line)
            if name is not None:
                self.current, self.seen_at = name, t
        if (
            self.current is not None
            and self.params.absent_after is not None
            and t - self.seen_at > self.params.absent_after
        ):
            self.current = None
        if self.current == self.reported:
            return None
        self.reported = self.current
        return RfidReading(tag=self.current, t=t)

    def _name(self, raw: str) -> str | None:
        name = self.tags.get(raw.upper())
        if name is None and self.params.unknown == "raw" and _TAG.match(raw):
            name = raw
        if name is None and raw not in self._unknown:
            self._unknown.add(raw)
            self.log.warning("rfid_unknown_tag", raw=raw[:80], known=sorted(self.tags))
        return name
