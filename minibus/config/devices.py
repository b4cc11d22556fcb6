"""The device registry: every kind of sensor and actuator a robot can have, in one place.

A *kind* names a device (``photosensor``, ``rfid``, ...). A sensor kind reads one reading
model, and its *sense* says how a stimulus bound to it is perceived: ``level``
(``LightReading``: present while the level is below ``below``, until it rises above
``above``), ``tag`` (``RfidReading``: while the binding's tag is on the reader),
``presence`` (``CameraReading``: while someone is in front of it) or ``gesture``
(``TouchReading``: for ``hold`` s after each touch of the binding's gesture). Actuator
kinds (``leds``, ``eyes``, ``speaker``, ``motors``) take ``ActuatorCommand``s. A config
adds sensor kinds under ``devices: {<kind>: {sense: ..., mock: ...}}``.

Input: the config's ``devices:`` section. Output: a :class:`DeviceRegistry`, built by
:mod:`minibus.config.spec` (which refuses a bad ``devices:`` section) and read by the
sensor service, perception, the simulated user and ``minibus pub``;
:meth:`DeviceRegistry.sensor` raises ``KeyError`` for an unknown kind. No bus here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from minibus.bus.schemas import CameraReading, LightReading, Message, RfidReading, TouchReading

Sense = Literal["level", "tag", "presence", "gesture"]

#: the reading model of each sense
READINGS: dict[str, type[Message]] = {
    "level": LightReading,
    "tag": RfidReading,
    "presence": CameraReading,
    "gesture": TouchReading,
}

#: the built-in sensor kinds and their senses (a kind's reading follows from its sense)
BUILTIN_SENSORS: dict[str, str] = {"photosensor": "level", "rfid": "tag", "camera": "presence", "touch": "gesture"}

#: the actuator kinds an ActuatorService can drive (the expression manager's resources)
ACTUATOR_KINDS: tuple[str, ...] = ("leds", "eyes", "speaker", "motors")

#: the generic mock sensor, told its kind and reading by the sensor service
GENERIC_MOCK = "hardware_adapters.mock.sensors:MockSensor"


@dataclass(frozen=True)
class DeviceKind:
    """One kind of device: a sensor (with its reading model and sense) or an actuator."""

    name: str
    role: Literal["sensor", "actuator"]
    sense: str | None = None
    mock: str | None = None  # default mock adapter (package.module:Class)

    @property
    def reading(self) -> type[Message] | None:
        return READINGS[self.sense] if self.sense else None

    @property
    def every_reading(self) -> bool:
        """Its readings are events (each one counts, FIFO), not levels (the latest wins)."""
        return self.sense == "gesture"


def _builtin() -> dict[str, DeviceKind]:
    kinds = {
        name: DeviceKind(name, "sensor", sense, f"hardware_adapters.mock.{name}:Mock{name.capitalize()}")
        for name, sense in BUILTIN_SENSORS.items()
    }
    kinds.update({name: DeviceKind(name, "actuator") for name in ACTUATOR_KINDS})
    return kinds


#: the kinds every robot knows
BUILTIN_KINDS: dict[str, DeviceKind] = _builtin()


def sensor_models(kinds: dict[str, DeviceKind] | None = None) -> dict[str, type[Message]]:
    """sensor kind -> its reading model, of ``kinds`` (default: the built-in ones)."""
    return {name: k.reading for name, k in (kinds or BUILTIN_KINDS).items() if k.role == "sensor"}


class DeviceKindSpec(BaseModel):
    """A sensor kind a config adds (``devices: {<kind>: {sense, mock}}``)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    sense: Sense = Field(description="how it is read: level, tag, presence or gesture")
    mock: str = Field(GENERIC_MOCK, description="its mock adapter, package.module:Class")


@dataclass(frozen=True)
class DeviceRegistry:
    """The built-in kinds plus the ones a config adds."""

    kinds: dict[str, DeviceKind]

    @classmethod
    def of(cls, added: dict[str, DeviceKindSpec] | None = None) -> DeviceRegistry:
        kinds = dict(BUILTIN_KINDS)
        for name, spec in (added or {}).items():
            kinds[name] = DeviceKind(name, "sensor", spec.sense, spec.mock)
        return cls(kinds)

    def sensors(self) -> list[str]:
        return sorted(k for k, d in self.kinds.items() if d.role == "sensor")

    def actuators(self) -> list[str]:
        return sorted(k for k, d in self.kinds.items() if d.role == "actuator")

    def sensor(self, name: str) -> DeviceKind:
        """The sensor kind ``name``; a ``KeyError`` naming the known ones otherwise."""
        kind = self.kinds.get(name)
        if kind is None or kind.role != "sensor":
            raise KeyError(f"unknown sensor kind {name!r}; known: {', '.join(self.sensors())}")
        return kind
