"""The idle-motion manager's pure logic: when to blink and how fast to breathe.

No bus here. :class:`IdleMotion` is stepped with the robot time and the robot's state
and returns the spontaneous expressions to request, as :class:`Request` tuples. Its
only randomness is the blink jitter, drawn from the generator it is given.

- **blink**: every ``blink_period`` seconds, plus a jitter uniform in
  ``[-blink_jitter, +blink_jitter]`` drawn for each interval; never while sleeping
  (the eyes are closed): a blink due during sleep is skipped, and the next one is
  scheduled from the moment Mini wakes up.
- **breathe**: a heart-LED pulse whose rate (breaths per second) rises with the largest
  deficit, from ``rate_calm`` (no deficit, well-being high) to ``rate_stressed`` (a
  deficit at 100), and is multiplied by ``sleep_factor`` while sleeping. The request is
  re-sent when the rate has moved by at least ``rate_step`` or before the last one's
  ``breathe_duration`` runs out.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import NamedTuple

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator


class Request(NamedTuple):
    """A spontaneous expression to request."""

    name: str
    duration: float
    params: dict[str, float]


class IdleMotionSettings(BaseModel):
    """How Mini blinks and breathes: the idle-motion manager's params, used as they are."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    blink_period: float = Field(4.0, gt=0, description="seconds between blinks, on average")
    blink_jitter: float = Field(1.5, ge=0, description="blink interval jitter, ± seconds (uniform)")
    blink_duration: float = Field(0.5, gt=0, description="seconds a blink holds the eyes")
    rate_calm: float = Field(0.2, gt=0, description="breaths per second with no deficit")
    rate_stressed: float = Field(0.5, gt=0, description="breaths per second with a deficit at 100")
    sleep_factor: float = Field(0.6, gt=0, le=1, description="breathing rate factor while sleeping")
    rate_step: float = Field(0.02, ge=0, description="rate resolution; a smaller change is not re-sent")
    breathe_duration: float = Field(10.0, gt=0, description="seconds a breathe request holds the LEDs")
    priority: int = Field(1, ge=0, le=100, description="priority of the spontaneous expressions (low)")
    sleep_action: str | None = Field(
        None,
        description="the action of the processes during which Mini's eyes "
        "are closed (None: Mini never sleeps; shipped config: sleep)",
    )

    @model_validator(mode="after")
    def _consistent(self) -> IdleMotionSettings:
        if not 0 <= self.blink_jitter < self.blink_period:
            raise ValueError("need blink_period > 0 and 0 <= blink_jitter < blink_period")
        if not 0 < self.rate_calm <= self.rate_stressed:
            raise ValueError("need 0 < rate_calm <= rate_stressed")
        return self


def breathing_rate(settings: IdleMotionSettings, deficits: Mapping[str, float], sleeping: bool) -> float:
    """Breaths per second for this state, rounded to ``rate_step``."""
    arousal = min(1.0, max(deficits.values(), default=0.0) / 100.0)
    rate = settings.rate_calm + (settings.rate_stressed - settings.rate_calm) * arousal
    if sleeping:
        rate *= settings.sleep_factor
    step = settings.rate_step
    return round(round(rate / step) * step, 6) if step > 0 else rate


class IdleMotion:
    """Blink and breathe scheduling; call :meth:`step` once per clock step."""

    def __init__(self, settings: IdleMotionSettings, rng: np.random.Generator) -> None:
        self.s = settings
        self.rng = rng
        self.next_blink: float | None = None
        self.rate: float | None = None
        self.breathe_until = -np.inf

    def _schedule_blink(self, t: float) -> None:
        jitter = self.rng.uniform(-self.s.blink_jitter, self.s.blink_jitter) if self.s.blink_jitter else 0.0
        self.next_blink = t + self.s.blink_period + float(jitter)

    def step(self, t: float, deficits: Mapping[str, float], sleeping: bool, dt: float = 1.0) -> list[Request]:
        out: list[Request] = []
        if self.next_blink is None:
            self._schedule_blink(t)
        if sleeping:
            self.next_blink = None  # rescheduled from the moment Mini wakes up
        elif t >= self.next_blink:
            out.append(Request("blink", self.s.blink_duration, {}))
            self._schedule_blink(t)
        rate = breathing_rate(self.s, deficits, sleeping)
        if self.rate is None or abs(rate - self.rate) >= self.s.rate_step - 1e-9 or t + dt >= self.breathe_until:
            self.rate = rate
            self.breathe_until = t + self.s.breathe_duration
            out.append(Request("breathe", self.s.breathe_duration, {"rate": rate}))
        return out
