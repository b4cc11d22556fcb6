"""Perception logic, bus-free: raw readings to stimulus states, onsets/offsets, feedback.

State per stimulus: the raw condition (from the latest reading of the device that
perceives it, see :mod:`minibus.config.spec`; the senses: :meth:`Perception.reading`),
how long it has held, and the debounced state. A stimulus flips only when its raw
condition has differed from its state for at least ``debounce`` seconds (0: at once).
An injected stimulus (from ``minibus pub stimulus`` or a test) overrides the sensors
until it is turned off. Readings of devices that perceive nothing change nothing.

    p = Perception(params, spec.perceived.values())
    p.reading("rfid", RfidReading(tag="broccoli"))
    events, present = p.step(t)        # [(name, present)], {name: bool}
    p.touch("touch", TouchReading(...)) -> reward (signed float)"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from pydantic import BaseModel, ConfigDict, Field

from minibus.bus.schemas import CameraReading, LightReading, Message, RfidReading, TouchReading

if TYPE_CHECKING:  # the spec's bindings; no bus import here
    from minibus.config.spec import Perceived


class PerceptionParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    debounce: float = Field(0.0, ge=0, description="seconds a change must hold before it counts")
    caress_reward: float = Field(1.0, ge=0, description="reward per unit of caress intensity")
    hit_reward: float = Field(1.0, ge=0, description="punishment per unit of hit intensity")


@dataclass
class _Channel:
    state: bool = False
    raw: bool = False
    since: float | None = None  # when raw started to differ from state
    injected: bool | None = None
    touched: float | None = None  # gesture: when the last touch of its gesture came


@dataclass
class Perception:
    params: PerceptionParams
    perceived: Iterable[Perceived]
    channels: dict[str, _Channel] = field(default_factory=dict)
    user_id: str | None = None

    def __post_init__(self) -> None:
        self.perceived = list(self.perceived)
        self.by_device: dict[str, list[Perceived]] = {}
        for p in self.perceived:
            self.by_device.setdefault(p.device.name, []).append(p)
        self.channels = {p.stimulus: _Channel() for p in self.perceived}

    @property
    def stimuli(self) -> list[str]:
        return [p.stimulus for p in self.perceived]

    def reading(self, device: str, msg: Message) -> None:
        """Update the raw conditions of the stimuli ``device`` perceives from one of its readings.

        How a reading makes a stimulus present follows from its device's sense
        (:mod:`minibus.config.devices`): a level below the binding's ``below`` (hysteresis up
        to ``above``), the binding's tag on a tag reader, someone in front of a presence
        device, a touch of the binding's gesture within its ``hold`` seconds (see :meth:`step`).
        """
        for p in self.by_device.get(device, ()):
            ch = self.channels[p.stimulus]
            b = p.binding
            if isinstance(msg, LightReading):
                ch.raw = msg.level < b.below if not ch.raw else msg.level <= b.above
            elif isinstance(msg, RfidReading):
                ch.raw = msg.tag == p.tag
            elif isinstance(msg, CameraReading):
                ch.raw = msg.user_present
                self.user_id = msg.user_id if msg.user_present else None
            elif isinstance(msg, TouchReading) and msg.gesture == b.gesture:
                ch.touched = msg.t if ch.touched is None else max(ch.touched, msg.t)

    def inject(self, name: str, present: bool) -> None:
        """An external stimulus event: overrides the sensors while present."""
        if name in self.channels:
            self.channels[name].injected = True if present else None

    def touch(self, device: str, msg: TouchReading) -> float:
        """The signed feedback of one touch (a stimulus bound to its gesture is perceived too)."""
        self.reading(device, msg)
        p = self.params
        return msg.intensity * p.caress_reward if msg.gesture == "caress" else -msg.intensity * p.hit_reward

    def step(self, t: float) -> tuple[list[tuple[str, bool]], dict[str, bool]]:
        """Debounce every channel at time ``t``: the events and the current states."""
        events = []
        for p in self.perceived:
            name, ch = p.stimulus, self.channels[p.stimulus]
            if ch.touched is not None:
                ch.raw = t - ch.touched < p.binding.hold
            raw = True if ch.injected else ch.raw
            if raw == ch.state:
                ch.since = None
                continue
            if ch.since is None:
                ch.since = t
            if t - ch.since >= self.params.debounce:
                ch.state, ch.since = raw, None
                events.append((name, raw))
        return events, {name: ch.state for name, ch in self.channels.items()}
