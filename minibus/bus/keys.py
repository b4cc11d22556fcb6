"""Every Zenoh key expression Minibus uses, built in one place.

All keys live under ``mini/<robot_id>/`` so several robots can share one Zenoh network.
Services never format key strings themselves: they call a method of :class:`Keys`.

========================  ==============================================  =============
key                       message                                         publisher
========================  ==============================================  =============
mock/<kind>               reading a mock adapter is told to produce        simulated user,
                          (same models as sensor/<kind>)                   minibus pub
sensor/<kind>             raw reading (``LightReading``, ``RfidReading``,  adapters
                          ``CameraReading``, ``TouchReading``)
stimulus/<name>           ``Stimulus`` (onset/offset of a stimulus)        perception
perception                ``Perception`` (every stimulus, once per step)   perception
feedback                  ``Feedback`` (signed user reward)                perception
user/profile              ``UserProfile`` (current user's preferences)      user profiles
homeostasis/state         ``HomeostasisState``                             homeostasis
clock/tick/<phase>        ``Tick`` of one phase of a step                  clock
clock/ack/<service>       ``TickAck``                                      stepped services
dopamine/<action>         ``Dopamine`` telemetry of one motivation         dopamine
motivation                ``Motivation`` (all candidates' intensities)     dopamine
decision                  ``Decision``                                     arbiter
action/<name>/command     ``ActionCommand`` (start/pause/resume/stop)      arbiter
action/<name>/status      ``ActionStatus`` (lifecycle and effect)          actions
expression                ``Expression`` request                           actions, liveliness
actuator/<kind>           ``ActuatorCommand``                              expression manager
health/<service>          ``Health`` (heartbeat and queryable)             every service
alive/<service>           liveliness token                                 every service
topics/<service>          ``ServiceTopics`` (queryable: minibus graph)     every service
supervisor/<id>           ``SupervisorStatus`` (queryable: its groups)     every supervisor
========================  ==============================================  =============
"""

from __future__ import annotations

import re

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

    def relative(self, key: str) -> str:
        """``key`` without this robot's ``mini/<robot_id>/`` prefix (unchanged if not under it)."""
        return key[len(self.prefix) + 1:] if key.startswith(self.prefix + "/") else key

    def all(self) -> str:
        """Every key of this robot (``mini/<robot_id>/**``)."""
        return self._k("**")

    def service_of(self, key: str, family: str) -> str:
        """The last segment of ``key`` under ``family`` (e.g. the service of an alive token)."""
        head = self._k(family) + "/"
        if not key.startswith(head):
            raise ValueError(f"{key!r} is not under {head!r}")
        return key[len(head):].split("/", 1)[0]
