"""The liveliness manager's pure logic: when to blink and how fast to breathe.

No bus here. :class:`Liveliness` is stepped with the robot time and the robot's state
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

from dataclasses import dataclass
from typing import Mapping, NamedTuple

import numpy as np


class Request(NamedTuple):
    """A spontaneous expression to request."""

    name: str
    duration: float
    params: dict[str, float]


@dataclass(frozen=True)
class LivelinessSettings:
    blink_period: float = 4.0
    blink_jitter: float = 1.5
    blink_duration: float = 0.5
    rate_calm: float = 0.2
    rate_stressed: float = 0.5
    sleep_factor: float = 0.6
    rate_step: float = 0.02
    breathe_duration: float = 10.0

    def __post_init__(self) -> None:
        if self.blink_period <= 0 or not 0 <= self.blink_jitter < self.blink_period:
            raise ValueError("need blink_period > 0 and 0 <= blink_jitter < blink_period")
        if not 0 < self.rate_calm <= self.rate_stressed:
            raise ValueError("need 0 < rate_calm <= rate_stressed")
        if not 0 < self.sleep_factor <= 1:
            raise ValueError("need 0 < sleep_factor <= 1")


def breathing_rate(settings: LivelinessSettings, deficits: Mapping[str, float], sleeping: bool) -> float:
    """Breaths per second for this state, rounded to ``rate_step``."""
    arousal = min(1.0, max(deficits.values(), default=0.0) / 100.0)
    rate = settings.rate_calm + (settings.rate_stressed - settings.rate_calm) * arousal
    if sleeping:
        rate *= settings.sleep_factor
    step = settings.rate_step
    return round(round(rate / step) * step, 6) if step > 0 else rate


class Liveliness:
    """Blink and breathe scheduling; call :meth:`step` once per clock step."""

    def __init__(self, settings: LivelinessSettings, rng: np.random.Generator) -> None:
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
