"""The simulated user's pure logic: what the world does in reply to Mini's requests.

No bus here. :class:`SimUser` is given what it heard (``ask_for_<stimulus>`` requests,
action statuses) and, once per step, the robot time and returns the world changes to
make, as :class:`WorldCommand` tuples ``(device kind, reading)`` for the mock adapters.
How it behaves is its :class:`Scenario` (:func:`load_scenario`); what it does each step
is :meth:`SimUser.step`; each stimulus is brought on the device the robot perceives it
with (:class:`Sense`, :meth:`SimUser.bring`).
All randomness comes from the generator it is given, drawn in a fixed order per step
(new requests sorted by stimulus, then the touch), so the same seed and inputs give
the same world.

Failure: a scenario file that cannot be read or validated, or brings unknown stimuli, and
a stimulus no device brings are a ConfigError; requests for stimuli it does not know are
ignored (kept in ``SimUser.ignored``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, NamedTuple

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from minibus.bus.schemas import CameraReading, LightReading, Message, RfidReading, TouchReading
from minibus.errors import ConfigError, format_validation_error

ENDED = ("stopped", "finished", "idle")


class Scenario(BaseModel):
    """How the simulated user behaves (``config/scenarios/*.yaml``)."""

    model_config = ConfigDict(extra="forbid")

    name: str = ""
    description: str = ""
    brings: list[str] | Literal["all"] = Field("all", description="stimuli the user brings when asked")
    delay_min: float = Field(2.0, ge=0, description="seconds from a request to the stimulus, at least")
    delay_max: float = Field(8.0, ge=0, description="... at most")
    hold_max: float = Field(60.0, gt=0, description="seconds a stimulus stays at most")
    attitude: Literal["friendly", "unfriendly"] = "friendly"
    touch_prob: float = Field(0.3, ge=0, le=1, description="probability of a touch per step while playing")
    touch_intensity: tuple[float, float] = Field((0.5, 1.0), description="touch intensity U(lo, hi), lo > 0")
    user_id: str | None = Field(None, pattern=r"^[a-z][a-z0-9_]*$", description="who the user is (camera face id)")
    present: bool = Field(False, description="the user is in front of Mini by default")
    dark_level: float = Field(0.05, ge=0, le=1, description="light level with the lights off")
    light_level: float = Field(0.8, ge=0, le=1, description="light level with the lights on")
    interaction_stimulus: str | None = Field(
        None,
        description="the stimulus whose action the user touches Mini "
        "during (default: the robot's user stimulus, seen by a presence device)",
    )
    visit_every: float | None = Field(
        None,
        gt=0,
        description="the user also comes by on their own every this "
        "many seconds (first visit at visit_every), asked or not",
    )
    visit_stay: float = Field(20.0, gt=0, description="seconds an unasked visit lasts if Mini does not play")
    offer_probability: float = Field(
        0.0,
        ge=0,
        le=1,
        description="with each request, the probability that each other stimulus comes along unasked (one per device)",
    )
    patience: float | None = Field(
        None, gt=0, description="seconds a brought stimulus stays if its action never runs (default hold_max)"
    )
    take_back: Literal["each", "all"] = Field(
        "each",
        description="each: a stimulus goes when its own action "
        "ends; all: everything stays until an action has finished",
    )

    @model_validator(mode="after")
    def _ranges(self) -> Scenario:
        if self.delay_min > self.delay_max:
            raise ValueError(f"delay_min {self.delay_min} > delay_max {self.delay_max}")
        lo, hi = self.touch_intensity
        if not 0 < lo <= hi <= 100:
            raise ValueError(f"touch_intensity must be 0 < lo <= hi <= 100, got {[lo, hi]}")
        if self.dark_level >= self.light_level:
            raise ValueError("dark_level must be below light_level")
        return self


def load_scenario(path: Path, stimuli: set[str] | None = None) -> Scenario:
    """Read and validate a scenario file; unknown stimuli in ``brings`` are an error."""
    try:
        raw = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"scenario {path} does not exist") from None
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"scenario {path}: cannot read: {exc}") from None
    try:
        sc = Scenario.model_validate(raw if raw is not None else {})
    except ValidationError as exc:
        raise ConfigError(f"scenario {path}: {format_validation_error(exc, first=True)}") from None
    if stimuli and sc.brings != "all":
        unknown = sorted(set(sc.brings) - stimuli)
        if unknown:
            raise ConfigError(f"scenario {path}: brings unknown stimulus {unknown[0]!r}; known: {sorted(stimuli)}")
    return sc


class Sense(NamedTuple):
    """How the world brings one stimulus: on ``device``, read as ``sense`` (minibus.config.devices);
    ``what``: the tag (tag readers) or gesture (gesture devices)."""

    device: str
    sense: str
    what: str | None = None


def senses_of(perceived) -> dict[str, Sense]:
    """stimulus -> :class:`Sense`, from the robot spec's ``perceived`` bindings."""
    out = {}
    for p in perceived:
        what = p.tag if p.device.sense == "tag" else p.binding.gesture
        out[p.stimulus] = Sense(p.device.name, p.device.sense, what)
    return out


class WorldCommand(NamedTuple):
    """A reading a mock adapter is told to produce: publish ``reading`` on ``mock/<kind>``."""

    kind: str
    reading: Message


@dataclass
class InPlace:
    stimulus: str
    since: float
    ran: bool = False  # its action has been seen running since it was brought
    hold: float | None = None  # seconds it stays if its action never runs (default: hold_max)


@dataclass
class SimUser:
    """The simulated user: feed it with :meth:`heard_expression` / :meth:`heard_status`, then :meth:`step`."""

    scenario: Scenario
    actions: dict[str, str]  # stimulus -> action
    rng: np.random.Generator
    senses: dict[str, Sense]  # stimulus -> the device it is brought on
    feedback_device: str | None = None  # where the user's touches during play go
    requests: dict[str, float] = field(default_factory=dict)  # heard, not yet scheduled: stimulus -> t
    pending: dict[str, float] = field(default_factory=dict)  # stimulus -> due time
    in_place: dict[str, InPlace] = field(default_factory=dict)
    status: dict[str, str] = field(default_factory=dict)  # action -> latest state
    started: bool = False
    next_visit: float | None = None
    ignored: set[str] = field(default_factory=set)  # requested stimuli it does not know

    def __post_init__(self) -> None:
        missing = sorted(set(self.actions) - set(self.senses))
        if missing:
            raise ConfigError(f"simulated user: no device brings stimulus {missing[0]!r}")
        self.interaction = self.scenario.interaction_stimulus or next(
            (st for st, se in self.senses.items() if se.sense == "presence"), None
        )
        self.sense_of = {se.device: se.sense for se in self.senses.values()}

    def device(self, stimulus: str) -> str:
        return self.senses[stimulus].device

    def brings(self, stimulus: str) -> bool:
        return self.scenario.brings == "all" or stimulus in self.scenario.brings

    # -- what it hears between steps ---------------------------------------------------
    def heard_expression(self, name: str, t: float) -> None:
        if not name.startswith("ask_for_"):
            return
        stimulus = name[len("ask_for_") :]
        if stimulus not in self.actions:
            self.ignored.add(stimulus)
            return
        self.requests.setdefault(stimulus, t)

    def heard_status(self, action: str, state: str) -> None:
        self.status[action] = state
        if state == "running":
            for place in self.in_place.values():
                if self.actions.get(place.stimulus) == action:
                    place.ran = True

    # -- one step -----------------------------------------------------------------------
    def default(self, device: str, t: float) -> WorldCommand | None:
        """The device's reading with nothing brought (``None``: a gesture device, untouched)."""
        s = self.scenario
        sense = self.sense_of[device]
        if sense == "level":
            return WorldCommand(device, LightReading(level=s.light_level, t=t))
        if sense == "presence":
            return WorldCommand(
                device, CameraReading(user_present=s.present, user_id=s.user_id if s.present else None, t=t)
            )
        if sense == "tag":
            return WorldCommand(device, RfidReading(tag=None, t=t))
        return None

    def bring(self, stimulus: str, t: float) -> WorldCommand:
        """The reading that brings ``stimulus`` on the device the robot perceives it with
        (its :class:`Sense`, from the robot spec's bindings): a level device goes dark
        (``dark_level``; back to ``light_level``), a tag reader gets the binding's tag, a
        presence device sees the user (``user_id``), and a gesture device is touched with
        the binding's gesture every step while the stimulus is in place (intensity
        ``U(lo, hi)``)."""
        device, sense, what = self.senses[stimulus]
        s = self.scenario
        if sense == "level":
            return WorldCommand(device, LightReading(level=s.dark_level, t=t))
        if sense == "presence":
            return WorldCommand(device, CameraReading(user_present=True, user_id=s.user_id, t=t))
        if sense == "tag":
            return WorldCommand(device, RfidReading(tag=what, t=t))
        lo, hi = s.touch_intensity
        return WorldCommand(
            device, TouchReading(gesture=what, intensity=float(self.rng.uniform(lo, hi)), user_id=s.user_id, t=t)
        )

    def _offer(self, asked: str, due: float) -> None:
        """The user of a visit for ``asked`` also brings, unasked, each other stimulus with
        ``offer_probability``, one per device (an RFID reader holds one object)."""
        used = {self.device(asked)} | {self.device(o) for o, when in self.pending.items() if when == due}
        for other in sorted(self.actions):
            if other == asked or not self.brings(other) or other in self.pending or other in self.in_place:
                continue
            if self.rng.random() < self.scenario.offer_probability and self.device(other) not in used:
                self.pending[other] = due
                used.add(self.device(other))

    def step(self, t: float) -> list[WorldCommand]:
        """The world changes of the step at robot time ``t``:

        1. new requests (heard since the last step) for a stimulus the scenario brings, that
           is neither pending nor in place, get a delay ``U(delay_min, delay_max)``; due at
           ``request.t + delay``. With ``offer_probability`` > 0 (a user who shows several
           things at once) each other stimulus it brings, on a device the visit does not use
           yet, comes along unasked with that probability (drawn in stimulus order), due at
           the same time;
        2. a stimulus in place is taken away (device back to its default) when the action it
           enables stopped, finished or went idle after it ran, or ``hold_max`` seconds after
           it was brought (``patience`` seconds if its action never ran, when set). With
           ``take_back: all`` a stimulus stays when Mini leaves its action for another one,
           and the user takes everything away once an action it brought for has finished
           (its deficit reached 0): the visit is over;
        3. a due request is brought. The RFID reader holds one object: bringing water while
           broccoli is on it replaces the broccoli;
        4. with ``visit_every`` set, the user also comes by unasked every ``visit_every``
           seconds and stays ``visit_stay`` seconds (longer if Mini plays: until play ends);
        5. while the interaction action (the one the interaction stimulus enables: the user
           being there, play) runs, with probability ``touch_prob`` the user touches Mini: a
           friendly one caresses, an unfriendly one hits, intensity ``U(lo, hi)``.
        """
        s = self.scenario
        out: list[WorldCommand] = []
        if not self.started:
            self.started = True
            devices = dict.fromkeys(se.device for se in self.senses.values())
            out += [c for c in (self.default(d, t) for d in devices) if c is not None]
        for stimulus in sorted(self.requests):
            asked_at = self.requests[stimulus]
            if self.brings(stimulus) and stimulus not in self.pending and stimulus not in self.in_place:
                due = asked_at + float(self.rng.uniform(s.delay_min, s.delay_max))
                self.pending[stimulus] = due
                if s.offer_probability > 0:
                    self._offer(stimulus, due)
        self.requests.clear()
        visit_over = s.take_back == "all" and any(
            place.ran and self.status.get(self.actions[place.stimulus]) == "finished"
            for place in self.in_place.values()
        )
        for stimulus in sorted(self.in_place):
            place = self.in_place[stimulus]
            # take_back all: what was brought stays while Mini moves between actions
            ended = place.ran and s.take_back == "each" and self.status.get(self.actions[stimulus]) in ENDED
            hold = s.hold_max if place.ran or place.hold is None else place.hold
            if visit_over or ended or t - place.since >= hold:
                del self.in_place[stimulus]
                back = self.default(self.device(stimulus), t)
                if back is not None:
                    out.append(back)
            elif self.senses[stimulus].sense == "gesture" and place.since < t:
                out.append(self.bring(stimulus, t))  # touched again every step while it stays
        for stimulus in sorted(st for st, due in self.pending.items() if due <= t):
            del self.pending[stimulus]
            device = self.device(stimulus)
            for other in [o for o in self.in_place if self.device(o) == device]:  # one object per reader
                del self.in_place[other]
            self.in_place[stimulus] = InPlace(stimulus, t, hold=s.patience)
            out.append(self.bring(stimulus, t))
        if s.visit_every is not None:
            if self.next_visit is None:
                self.next_visit = s.visit_every
            visitor = self.interaction
            if visitor is not None and t >= self.next_visit:
                self.next_visit += s.visit_every
                if visitor not in self.in_place and visitor not in self.pending:
                    self.in_place[visitor] = InPlace(visitor, t, hold=s.visit_stay)
                    out.append(self.bring(visitor, t))
        play = self.actions.get(self.interaction) if self.interaction else None
        if play is not None and self.feedback_device and self.status.get(play) == "running" and s.touch_prob > 0:
            if self.rng.random() < s.touch_prob:
                lo, hi = s.touch_intensity
                out.append(
                    WorldCommand(
                        self.feedback_device,
                        TouchReading(
                            gesture="caress" if s.attitude == "friendly" else "hit",
                            intensity=float(self.rng.uniform(lo, hi)),
                            user_id=s.user_id,
                            t=t,
                        ),
                    )
                )
        return out
