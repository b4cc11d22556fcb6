"""Perception logic, bus-free: raw readings to stimulus states, onsets/offsets, feedback.

State per stimulus: the raw condition (from the latest reading), how long it has held,
and the debounced state. A stimulus flips only when its raw condition has differed from
its state for at least ``debounce`` seconds (0: at once). An injected stimulus (from
``minibus pub stimulus`` or a test) overrides the sensors until it is turned off.

    p = Perception(params, stimuli=["lights_off", "broccoli", "water", "user"])
    p.reading("rfid", RfidReading(tag="broccoli"))
    events, present = p.step(t)        # [(name, present)], {name: bool}
    p.touch(TouchReading(...)) -> reward (signed float)
"""

from __future__ import annotations

from dataclasses import dataclass, field

from pydantic import BaseModel, ConfigDict, Field

from minibus.errors import ConfigError
from minibus.schemas import CameraReading, LightReading, Message, RfidReading, TouchReading


class PerceptionParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    dark_below: float = Field(0.2, ge=0, le=1, description="lights_off starts below this light level")
    light_above: float = Field(0.3, ge=0, le=1, description="lights_off ends above this level (hysteresis)")
    dark_stimulus: str = "lights_off"
    user_stimulus: str = "user"
    rfid_tags: dict[str, str] = Field(default_factory=lambda: {"broccoli": "broccoli", "water": "water"},
                                      description="RFID tag -> stimulus")
    debounce: float = Field(0.0, ge=0, description="seconds a change must hold before it counts")
    caress_reward: float = Field(1.0, ge=0, description="reward per unit of caress intensity")
    hit_reward: float = Field(1.0, ge=0, description="punishment per unit of hit intensity")


@dataclass
class _Channel:
    state: bool = False
    raw: bool = False
    since: float | None = None  # when raw started to differ from state
    injected: bool | None = None


@dataclass
class Perception:
    params: PerceptionParams
    stimuli: list[str]
    channels: dict[str, _Channel] = field(default_factory=dict)
    user_id: str | None = None

    def __post_init__(self) -> None:
        p = self.params
        if p.light_above < p.dark_below:
            raise ConfigError("perception: light_above must be >= dark_below")
        for name in [p.dark_stimulus, p.user_stimulus, *p.rfid_tags.values()]:
            if name not in self.stimuli:
                raise ConfigError(f"perception: stimulus {name!r} is not in the config's processes "
                                  f"({', '.join(self.stimuli)})")
        self.channels = {name: _Channel() for name in self.stimuli}

    def reading(self, device: str, msg: Message) -> None:
        """Update the raw conditions from one sensor reading."""
        p = self.params
        if isinstance(msg, LightReading):
            ch = self.channels[p.dark_stimulus]
            ch.raw = msg.level < p.dark_below if not ch.raw else msg.level <= p.light_above
        elif isinstance(msg, RfidReading):
            for tag, name in p.rfid_tags.items():
                self.channels[name].raw = msg.tag == tag
        elif isinstance(msg, CameraReading):
            self.channels[p.user_stimulus].raw = msg.user_present
            self.user_id = msg.user_id if msg.user_present else None

    def inject(self, name: str, present: bool) -> None:
        """An external stimulus event: overrides the sensors while present."""
        if name in self.channels:
            self.channels[name].injected = True if present else None

    def touch(self, msg: TouchReading) -> float:
        p = self.params
        return msg.intensity * p.caress_reward if msg.gesture == "caress" else -msg.intensity * p.hit_reward

    def step(self, t: float) -> tuple[list[tuple[str, bool]], dict[str, bool]]:
        """Debounce every channel at time ``t``: the events and the current states."""
        events = []
        for name, ch in self.channels.items():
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
