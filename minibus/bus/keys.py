"""Every key expression of a robot, and the message each of the framework's keys carries.

All keys live under ``mini/<robot_id>/`` so several robots can share one Zenoh network.
A framework key is built by a method of :class:`Keys` (``keys.decision()``); a key of a
service's own by :meth:`Keys.key` (``keys.key("mood")`` is ``mini/<robot>/mood``), never by
formatting strings. :data:`MESSAGES` maps each :class:`Keys` method to the model its key
carries (the one place that says so; ``sensor``/``mock`` carry the reading of the device's
kind, :func:`builtin_models` expands them); a service's own keys and models are declared by
the service and gathered by :mod:`minibus.observe.catalog`. Invalid segments are a ValueError.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping

from minibus.bus import schemas as s

ROOT = "mini"
WILD = "*"
_SEGMENT = re.compile(r"^[A-Za-z0-9_\-.]+$")


def check_segment(value: str, what: str = "key segment") -> str:
    """Return ``value`` if it is a safe single key segment (no ``/``, wildcard or ``$``)."""
    if value == WILD:
        return value
    if not isinstance(value, str) or not _SEGMENT.fullmatch(value):
        raise ValueError(f"invalid {what} {value!r}: use letters, digits, '_', '-' or '.'")
    return value


class Keys:
    """Key expressions of one robot. ``Keys("mini").sensor("rfid")`` is
    ``"mini/mini/sensor/rfid"``; pass ``"*"`` as a name to get a one-level wildcard."""

    __slots__ = ("robot_id", "prefix")

    def __init__(self, robot_id: str) -> None:
        self.robot_id = check_segment(robot_id, "robot id")
        self.prefix = f"{ROOT}/{robot_id}"

    def _k(self, *parts: str) -> str:
        return "/".join((self.prefix, *parts))

    def sensor(self, kind: str) -> str:
        return self._k("sensor", check_segment(kind, "sensor kind"))

    def mock(self, kind: str) -> str:
        return self._k("mock", check_segment(kind, "sensor kind"))

    def user_profile(self) -> str:
        return self._k("user", "profile")

    def stimulus(self, name: str) -> str:
        return self._k("stimulus", check_segment(name, "stimulus"))

    def perception(self) -> str:
        return self._k("perception")

    def feedback(self) -> str:
        return self._k("feedback")

    def homeostasis_state(self) -> str:
        return self._k("homeostasis", "state")

    def clock_tick(self, phase: int | str = WILD) -> str:
        """Ticks of one phase (``clock/tick/<phase>``); the default ``*`` matches every phase."""
        return self._k("clock", "tick", str(int(phase)) if phase != WILD else WILD)

    def clock_ack(self, service: str) -> str:
        return self._k("clock", "ack", check_segment(service, "service name"))

    def dopamine(self, action: str) -> str:
        return self._k("dopamine", check_segment(action, "action"))

    def motivation(self) -> str:
        return self._k("motivation")

    def decision(self) -> str:
        return self._k("decision")

    def action_command(self, name: str) -> str:
        return self._k("action", check_segment(name, "action"), "command")

    def action_status(self, name: str) -> str:
        return self._k("action", check_segment(name, "action"), "status")

    def expression(self) -> str:
        return self._k("expression")

    def actuator(self, kind: str) -> str:
        return self._k("actuator", check_segment(kind, "actuator kind"))

    def health(self, service: str) -> str:
        return self._k("health", check_segment(service, "service name"))

    def supervisor(self, name: str) -> str:
        """A supervisor's status (queryable): the state of every group it runs."""
        return self._k("supervisor", check_segment(name, "supervisor name"))

    def alive(self, service: str) -> str:
        return self._k("alive", check_segment(service, "service name"))

    def topics(self, service: str) -> str:
        return self._k("topics", check_segment(service, "service name"))

    def key(self, relative: str) -> str:
        """A key (or key expression: ``*``, ``**``) of this robot by its path under the
        prefix: ``key("mood")`` is ``mini/<robot_id>/mood``; for a service's own keys."""
        parts = relative.strip("/").split("/") if isinstance(relative, str) else [relative]
        return self._k(*(p if p == "**" else check_segment(p, "key segment") for p in parts))

    def relative(self, key: str) -> str:
        """``key`` without this robot's ``mini/<robot_id>/`` prefix (unchanged if not under it)."""
        return key[len(self.prefix) + 1 :] if key.startswith(self.prefix + "/") else key

    def all(self) -> str:
        """Every key of this robot (``mini/<robot_id>/**``)."""
        return self._k("**")

    def service_of(self, key: str, family: str) -> str:
        """The last segment of ``key`` under ``family`` (e.g. the service of an alive token)."""
        head = self._k(family) + "/"
        if not key.startswith(head):
            raise ValueError(f"{key!r} is not under {head!r}")
        return key[len(head) :].split("/", 1)[0]


#: the model each key family of :class:`Keys` carries (None: a liveliness token, no message);
#: ``sensor`` and ``mock`` carry their device kind's reading (:func:`builtin_models`)
MESSAGES: dict[str, type[s.Message] | None] = {
    "sensor": None,
    "mock": None,
    "alive": None,
    "user_profile": s.UserProfile,
    "stimulus": s.Stimulus,
    "perception": s.Perception,
    "feedback": s.Feedback,
    "homeostasis_state": s.HomeostasisState,
    "clock_tick": s.Tick,
    "clock_ack": s.TickAck,
    "dopamine": s.Dopamine,
    "motivation": s.Motivation,
    "decision": s.Decision,
    "action_command": s.ActionCommand,
    "action_status": s.ActionStatus,
    "expression": s.Expression,
    "actuator": s.ActuatorCommand,
    "health": s.Health,
    "supervisor": s.SupervisorStatus,
    "topics": s.ServiceTopics,
}
#: the methods of :class:`Keys` that build no key of a message family
HELPERS = ("key", "relative", "all", "service_of")


def builtin_models(keys: Keys, readings: Mapping[str, type[s.Message]]) -> dict[str, type[s.Message]]:
    """Key expression -> model of every framework key of ``keys``' robot (``*`` for a name),
    ``sensor/<kind>`` and ``mock/<kind>`` for each kind of ``readings`` (kind -> reading)."""
    out: dict[str, type[s.Message]] = {}
    for kind, reading in readings.items():
        out[keys.sensor(kind)] = out[keys.mock(kind)] = reading
    for name, model in MESSAGES.items():
        if model is not None:
            build: Callable[..., str] = getattr(keys, name)
            out[build(*([WILD] * (build.__code__.co_argcount - 1)))] = model
    return out
