"""Bounded trust: what makes a valid message *plausible* (the ``trust:`` config section).

A message that parses can still be a lie: a step far in the future, a reward of 1.7e308,
ten megabytes of JSON, five thousand touches a second. :class:`TrustSettings` holds the
bounds; :func:`check` (and :func:`guard`, the same checks looked up once per class) says
whether one decoded message is plausible against the service's clock step: ``None``, or
the reason; :class:`RateLimiter` keeps token buckets per source over a time the caller
supplies (simulated time in simulation, so a seeded run stays deterministic).

The bus applies the checks at the edge (:mod:`minibus.bus`), the services the rate limits
where they consume a stream. Every violation is a *reject*: counted in the service's
``rejected`` counter and logged, never a state change. No bus import.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

from pydantic import BaseModel, ConfigDict, Field


class TrustSettings(BaseModel):
    """The bounds every service applies to what it hears."""

    model_config = ConfigDict(extra="forbid")

    step_window: int = Field(
        300, ge=1, description="a message's step must be within this many steps of the service's current step"
    )
    max_payload: int = Field(65536, ge=256, description="bytes; a larger payload is rejected before decoding")
    max_reward: float = Field(100.0, gt=0, allow_inf_nan=False, description="|feedback reward| bound")
    max_intensity: float = Field(
        1e6, gt=0, allow_inf_nan=False, description="|motivation intensity| and |dopamine value| bound"
    )
    max_effect: float = Field(100.0, gt=0, allow_inf_nan=False, description="an action's deficit reduction bound")
    stimulus_rate: float = Field(5.0, gt=0, description="injected stimulus events per second, per source")
    stimulus_burst: int = Field(10, ge=1)
    feedback_rate: float = Field(5.0, gt=0, description="feedback messages per second, per source")
    feedback_burst: int = Field(10, ge=1)
    preview_rate: float = Field(
        2.0,
        gt=0,
        description="real time: decisions on previews per second (the arbiter's pause/resume commands between steps)",
    )
    preview_burst: int = Field(4, ge=1)
    max_sources: int = Field(32, ge=1, description="sources tracked per stream; the oldest is forgotten")

    @classmethod
    def of(cls, raw: dict[str, Any] | None) -> TrustSettings:
        """The ``trust:`` section of a robot config (defaults when absent)."""
        section = (raw or {}).get("trust") or {}
        return cls.model_validate(section)


def _bad(x: float, bound: float) -> bool:
    return not math.isfinite(x) or abs(x) > bound


def _feedback(msg: Any, s: TrustSettings) -> str | None:
    if _bad(msg.reward, s.max_reward):
        return f"reward {msg.reward!r} is outside ±{s.max_reward:g}"
    return None


def _motivation(msg: Any, s: TrustSettings) -> str | None:
    for field in ("intensities", "anticipation"):
        for action, x in getattr(msg, field).items():
            if _bad(x, s.max_intensity):
                return f"{field}.{action} {x!r} is outside ±{s.max_intensity:g}"
    return None


def _decision(msg: Any, s: TrustSettings) -> str | None:
    if _bad(msg.intensity, s.max_intensity):
        return f"intensity {msg.intensity!r} is outside ±{s.max_intensity:g}"
    return None


def _dopamine(msg: Any, s: TrustSettings) -> str | None:
    for field in ("dopamine", "expected_reward", "value", "reward_dopamine", "pleasure"):
        if _bad(getattr(msg, field), s.max_intensity):
            return f"{field} {getattr(msg, field)!r} is outside ±{s.max_intensity:g}"
    return None


def _action_status(msg: Any, s: TrustSettings) -> str | None:
    for process, x in msg.effect.items():
        if not math.isfinite(x) or x < 0 or x > s.max_effect:
            return f"effect.{process} {x!r} is outside 0..{s.max_effect:g}"
    return None


#: the value bounds of each message type, by class name (the others have none but the step)
_VALUES = {
    "Feedback": _feedback,
    "Motivation": _motivation,
    "Decision": _decision,
    "Dopamine": _dopamine,
    "ActionStatus": _action_status,
}
_BY_CLASS: dict[type, Any] = {}


def check(msg: Any, current_step: int | None, s: TrustSettings) -> str | None:
    """Why ``msg`` is implausible for a service at ``current_step`` (``None``: it is not)."""
    step = getattr(msg, "step", None)
    if step is not None and current_step is not None and abs(step - current_step) > s.step_window:
        return f"step {step} is outside {current_step} ± {s.step_window}"
    cls = type(msg)
    values = _BY_CLASS.get(cls, _VALUES)
    if values is _VALUES:  # first message of this class: look its checks up once
        values = _BY_CLASS[cls] = _VALUES.get(cls.__name__)
    return values(msg, s) if values is not None else None


def guard(s: TrustSettings, current_step: Callable[[], int | None]) -> Callable[[Any], str | None]:
    """:func:`check` bound to one service's settings and clock (``current_step()``): the
    same answers, with each message class's checks (has it a step, which value bounds)
    looked up once, so a message that has neither costs a dictionary lookup."""
    window = s.step_window
    plans: dict[type, tuple[bool, Any]] = {}

    def guard_(msg: Any) -> str | None:
        plan = plans.get(type(msg))
        if plan is None:
            cls = type(msg)
            fields = getattr(cls, "model_fields", None)
            has_step = "step" in fields if fields is not None else hasattr(msg, "step")
            plan = plans[cls] = (has_step, _VALUES.get(cls.__name__))
        has_step, values = plan
        if has_step:
            step = getattr(msg, "step", None)
            if step is not None:
                current = current_step()
                if current is not None and abs(step - current) > window:
                    return f"step {step} is outside {current} ± {window}"
        return values(msg, s) if values is not None else None

    return guard_


class RateLimiter:
    """A token bucket per source: ``rate`` tokens a second, at most ``burst`` saved up.

    ``allow(source, now)`` takes a token if there is one. ``now`` is whatever time the
    caller steps in (seconds); at most ``max_sources`` buckets are kept (the least
    recently used is forgotten), so a stream of invented source names cannot grow memory.
    """

    def __init__(self, rate: float, burst: int, max_sources: int = 32) -> None:
        self.rate, self.burst, self.max_sources = float(rate), float(burst), max_sources
        self._buckets: OrderedDict[str, tuple[float, float]] = OrderedDict()  # source -> (tokens, at)

    def allow(self, source: str, now: float) -> bool:
        tokens, at = self._buckets.pop(source, (self.burst, now))
        tokens = min(self.burst, tokens + max(0.0, now - at) * self.rate)
        ok = tokens >= 1.0
        if ok:
            tokens -= 1.0
        self._buckets[source] = (tokens, max(at, now))
        while len(self._buckets) > self.max_sources:
            self._buckets.popitem(last=False)
        return ok

    def __len__(self) -> int:
        return len(self._buckets)
