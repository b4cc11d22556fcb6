"""Every message that crosses the bus, as a pydantic v2 model.

Messages are JSON-encoded. Each carries ``v`` (the schema version, :data:`SCHEMA_VERSION`)
and rejects unknown fields, non-finite numbers and out-of-range values. Names of stimuli,
actions, processes and sensors are checked against a :class:`Vocabulary` when one is
given as validation context (``Model.model_validate_json(data, context=vocab.context())``);
the bus layer always passes the robot's vocabulary, so a name the config does not know
is rejected at the edge.

Times are seconds (``t``: simulated or wall time since the robot started); ``step`` is
the clock's step number.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Any, Final, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationInfo

SCHEMA_VERSION: Final = 1

# -- vocabulary -------------------------------------------------------------------------


@dataclass(frozen=True)
class Vocabulary:
    """The names a robot's config knows. Empty sets mean "not checked"."""

    stimuli: frozenset[str] = field(default_factory=frozenset)
    actions: frozenset[str] = field(default_factory=frozenset)
    processes: frozenset[str] = field(default_factory=frozenset)

    def context(self) -> dict[str, Any]:
        return {"vocabulary": self}


_SINGULAR = {"stimuli": "stimulus", "actions": "action", "processes": "process"}


def _known(kind: str) -> AfterValidator:
    def check(value: Any, info: ValidationInfo) -> Any:
        vocab = (info.context or {}).get("vocabulary")
        known: frozenset[str] = getattr(vocab, kind, frozenset()) if vocab else frozenset()
        if not known or value is None:
            return value
        names = value.keys() if isinstance(value, dict) else [value] if isinstance(value, str) else value
        for name in names:
            if name not in known:
                raise ValueError(f"unknown {_SINGULAR[kind]} {name!r}; known: {sorted(known)}")
        return value

    # marks a field the vocabulary checks (minibus.bus.local looks for it); setattr: a function has no such attribute to type
    setattr(check, "vocabulary_kind", kind)  # noqa: B010
    return AfterValidator(check)


Name = Annotated[str, Field(pattern=r"^[a-z][a-z0-9_]*$", max_length=64)]
StimulusName = Annotated[Name, _known("stimuli")]
ActionName = Annotated[Name, _known("actions")]
Seconds = Annotated[float, Field(ge=0, allow_inf_nan=False, description="seconds")]
Deficit = Annotated[float, Field(ge=0, le=100, allow_inf_nan=False, description="deficit, 0 (none) .. 100")]
Finite = Annotated[float, Field(allow_inf_nan=False)]
Step = Annotated[int, Field(ge=0, description="clock step number")]


class Message(BaseModel):
    """Base of every bus message: versioned, immutable, strict about unknown fields."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    v: Literal[1] = Field(SCHEMA_VERSION, description="schema version")


# -- raw sensor readings (hardware adapters -> perception) ------------------------------


class LightReading(Message):
    """Photosensor: ambient light level."""

    level: float = Field(ge=0, le=1, allow_inf_nan=False, description="light level, 0 (dark) .. 1 (bright)")
    t: Seconds = 0.0


class RfidReading(Message):
    """RFID reader: the tag on the reader, or ``None`` when it was taken away."""

    tag: Annotated[str, Field(pattern=r"^[A-Za-z0-9_\-]+$", max_length=64)] | None
    t: Seconds = 0.0


class CameraReading(Message):
    """Camera: whether a user is in front of the robot, and who, if recognised."""

    user_present: bool
    user_id: Name | None = None
    t: Seconds = 0.0


class TouchReading(Message):
    """Touch sensors: a caress or a hit with its intensity."""

    gesture: Literal["caress", "hit"]
    intensity: float = Field(gt=0, le=100, allow_inf_nan=False, description="touch intensity, > 0 (arbitrary units)")
    user_id: Name | None = None
    t: Seconds = 0.0


# -- perception -------------------------------------------------------------------------


class Stimulus(Message):
    """Onset (``present=True``) or offset of a stimulus."""

    name: StimulusName
    present: bool
    t: Seconds = 0.0
    step: Step | None = Field(
        None,
        description="the step perception saw it in; None when injected from "
        "outside (no step window applies: rate limits do)",
    )
    source: Name = Field("cli", description="perception, or who injected it (cli, a test)")


class Perception(Message):
    """Every stimulus the robot perceives now; published once per step."""

    step: Step
    t: Seconds
    present: Annotated[dict[Name, bool], _known("stimuli")]
    user_id: Name | None = None


class Feedback(Message):
    """A signed reward from the user: a caress is positive, a hit negative."""

    gesture: Literal["caress", "hit"]
    reward: Finite = Field(description="signed reward (caress > 0, hit < 0)")
    user_id: Name | None = None
    t: Seconds = 0.0
    step: Step | None = Field(
        None,
        description="the step perception felt it in; None when injected from "
        "outside (no step window applies: rate limits do)",
    )
    source: Name = Field(
        "perception", description="perception, or who injected it (cli, a test); feedback is rate-limited per source"
    )


# -- homeostasis, clock -----------------------------------------------------------------


class HomeostasisState(Message):
    """Deficit of every internal process and the robot's well-being."""

    step: Step
    t: Seconds
    deficits: Annotated[dict[Name, Deficit], _known("processes")]
    wellbeing: float = Field(ge=0, le=100, allow_inf_nan=False, description="well-being, 0 (lousy) .. 100 (ideal)")
    active: list[Name] = Field(default_factory=list, description="deficits that are active (d > threshold)")
    before: Annotated[dict[Name, Deficit], _known("processes")] = Field(
        default_factory=dict, description="deficits at the start of the step"
    )
    reductions: Annotated[
        dict[Name, Annotated[float, Field(ge=0, le=100, allow_inf_nan=False)]], _known("processes")
    ] = Field(default_factory=dict, description="deficit reduction Δd applied this step by the running action")
    action: ActionName | None = Field(None, description="the action whose effect was applied this step")


class Tick(Message):
    """One phase of one clock step of ``dt`` seconds.

    A step is ticked phase by phase (0, 1, ...): a stepped service works on the tick of
    its own phase, so within a step every phase sees what the earlier phases published.
    """

    step: Step
    phase: int = Field(0, ge=0, le=99, description="phase of the step")
    t: Seconds
    dt: float = Field(gt=0, allow_inf_nan=False, description="step length, seconds")
    mode: Literal["realtime", "sim"]


class TickAck(Message):
    """A stepped service has finished step ``step``."""

    service: Name
    step: Step
    phase: int = Field(0, ge=0, le=99)
    #: the other services of the same process that finished the same phase of the same
    #: step: one acknowledgement for a group (minibus.run.runner.GroupAcks)
    also: tuple[Name, ...] = Field((), max_length=64)


# -- dopamine and decision --------------------------------------------------------------


class Dopamine(Message):
    """Telemetry of one motivation (one action's channel in the current situation)."""

    action: ActionName
    step: Step
    t: Seconds
    situation: list[Name] = Field(default_factory=list, description="active deficits (processes)")
    dopamine: Finite = Field(description="regulated dopamine level δreg")
    expected_reward: Finite = Field(description="expected reward v")
    value: Finite = Field(0.0, description="gain readout V = w·x")
    reward_dopamine: Finite = Field(0.0, description="reward dopamine δvr")
    pleasure: Finite = Field(0.0, description="pleasure p")
    phi: Finite = Field(1.0, description="habituation factor φ")
    live: bool = Field(False, description="the channel's stimulus trace is alive")


class Motivation(Message):
    """Motivation intensity of every candidate action at this step."""

    step: Step
    t: Seconds
    intensities: Annotated[dict[Name, Finite], _known("actions")] = Field(
        description="motivation intensity M_a of each action whose stimulus is perceived"
    )
    candidates: list[Name] = Field(
        default_factory=list, description="actions that may start now (stimulus perceived and a deficit active)"
    )
    untried: list[Name] = Field(default_factory=list, description="actions whose channel never paid out")
    anticipation: Annotated[dict[Name, Finite], _known("actions")] = Field(
        default_factory=dict, description="M_a each action would have if its stimulus appeared now"
    )
    deficits: Annotated[dict[Name, Deficit], _known("processes")] = Field(default_factory=dict)
    preview: bool = Field(False, description="recomputed on a stimulus event between steps (real time)")


class Decision(Message):
    """The arbiter's choice: the action to run, or ``None`` to idle."""

    step: Step
    t: Seconds
    action: ActionName | None
    previous: ActionName | None = None
    reason: str = Field("", max_length=200)
    intensity: Finite = 0.0
    wants: ActionName | None = Field(None, description="the action Mini asks the user to enable")
    explored: bool = Field(False, description="chosen by exploration rather than greedily")
    preview: bool = Field(False, description="made on a real-time preview, between steps")


class ActionCommand(Message):
    """Lifecycle command from the arbiter to one action."""

    action: ActionName
    command: Literal["start", "pause", "resume", "stop"]
    step: Step = 0


class ActionStatus(Message):
    """An action's lifecycle state and the effect it applied this step."""

    action: ActionName
    state: Literal["idle", "running", "paused", "finished", "stopped"]
    step: Step = 0
    t: Seconds = 0.0
    effect: dict[Name, Finite] = Field(
        default_factory=dict, description="deficit reduction applied this step, per process"
    )


class UserProfile(Message):
    """The current user's preferences ``β`` per stimulus (Eq. 8); ``None`` user: nobody."""

    user_id: Name | None
    beta: Annotated[dict[Name, Annotated[float, Field(ge=0, le=10, allow_inf_nan=False)]], _known("stimuli")] = Field(
        default_factory=dict
    )
    t: Seconds = 0.0


# -- expression -------------------------------------------------------------------------


class Expression(Message):
    """A request for an expression (e.g. ``ask_for_broccoli``, ``blink``)."""

    name: Name
    source: Name
    priority: int = Field(0, ge=0, le=100, description="higher wins a conflict")
    duration: float = Field(1.0, gt=0, le=3600, allow_inf_nan=False, description="seconds")
    params: dict[str, str | float | int | bool] = Field(default_factory=dict)
    t: Seconds = 0.0


class ActuatorCommand(Message):
    """A command for one actuator (LEDs, eyes, speaker, motors)."""

    kind: Name
    command: str = Field(max_length=64)
    params: dict[str, str | float | int | bool] = Field(default_factory=dict)
    expression: Name | None = None
    t: Seconds = 0.0


# -- health -----------------------------------------------------------------------------


class Health(Message):
    """A service's heartbeat and counters."""

    service: Name
    pid: int
    host: str
    started_at: float = Field(description="wall clock, seconds since the epoch")
    uptime: Seconds
    msgs_in: int = 0
    msgs_out: int = 0
    rejected: int = 0
    dropped: int = 0
    errors: int = 0
    restarts: int = 0
    #: ``degraded``: running without its device (``minibus up --degraded``)
    state: Literal["starting", "running", "degraded", "stopping"] = "running"


class GroupState(BaseModel):
    """One child process of a supervisor, as the supervisor sees it."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    state: Literal["starting", "running", "restarting", "failed"]
    services: list[Annotated[str, Field(max_length=64)]]
    pid: int | None = None
    restarts: int = 0
    reason: str = Field("", max_length=300)


class SupervisorStatus(Message):
    """What one ``minibus up`` runs: ``degraded`` when a group was isolated (failed)."""

    supervisor: Name
    host: str = Field(max_length=255)
    state: Literal["running", "degraded", "stopping"]
    groups: dict[Annotated[str, Field(max_length=64)], GroupState] = Field(default_factory=dict)


class ServiceTopics(Message):
    """What one service subscribes to and publishes (its ``topics/<service>`` queryable), for
    ``minibus graph``. Keys are relative to ``mini/<robot_id>/``."""

    service: Name
    cls: str = Field(max_length=200, description="the service's class, module:Class")
    subscribes: list[str] = Field(default_factory=list, description="key expressions it subscribes to")
    declared: list[str] = Field(default_factory=list, description="key expressions its class declares it publishes")
    published: list[str] = Field(default_factory=list, description="keys it has published on so far")
