"""The expression manager's pure logic: expression definitions and resource arbitration.

No bus here. :class:`ExpressionTable` turns an expression request (a name and its
params) into one actuator command per resource; :class:`ResourceArbiter` decides which request
drives each resource, expires requests whose ``duration`` is over and returns the
actuator commands to publish, as plain :class:`Command` tuples.

Input: requests (name, source, priority, ``duration``, ``t``, params) and the robot time
``now`` in seconds. Output: the commands to publish, in resource order. The rules
(priority floor, all or nothing, pre-emption, a repeat extends its hold, rest commands)
are :class:`ResourceArbiter`'s docstring.
Failure: a definition driving an unknown resource, or none, is a ValueError when the
table is built; a request of an unknown name, or one that loses a resource to a higher
priority, is dropped (counted in ``ResourceArbiter.dropped``)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, NamedTuple

from minibus.config.devices import ACTUATOR_KINDS

Params = dict[str, str | float | int | bool]

#: the actuators of Mini (paper §3.1): mouth/cheek/ear/heart LEDs, eye screens, speaker, motors
RESOURCES = ACTUATOR_KINDS

#: what Mini says when it asks for a stimulus (``ask_for_<stimulus>``) the robot spec gives
#: no ``ask`` for: ``Can I have some <stimulus>?`` (the processes' ``ask`` say the rest)
DEFAULT_PHRASES: dict[str, str] = {}

#: the default definition table, the expressions of no process (an action's own comes from
#: its process's ``expression``); ``<stimulus>`` in a name is a pattern, and
#: ``{stimulus}`` / ``{phrase}`` in a string parameter are filled in from the request
DEFAULT_DEFINITIONS: dict[str, dict[str, Any]] = {
    "ask_for_<stimulus>": {
        "priority": 40,
        "commands": {
            "speaker": {"command": "say", "params": {"text": "{phrase}"}},
            "eyes": {"command": "look", "params": {"target": "user"}},
        },
    },
    "blink": {"priority": 0, "commands": {"eyes": {"command": "blink", "params": {"speed": 1.0}}}},
    "breathe": {
        "priority": 0,
        "commands": {"leds": {"command": "pulse", "params": {"part": "heart", "rate": 0.25, "low": 0.2, "high": 1.0}}},
    },
    "idle": {
        "priority": 0,
        "commands": {
            "eyes": {"command": "open"},
            "leds": {"command": "off"},
            "speaker": {"command": "silence"},
            "motors": {"command": "rest"},
        },
    },
}


class Command(NamedTuple):
    """One actuator command to publish on ``actuator/<kind>``."""

    kind: str
    command: str
    params: Params
    expression: str | None


@dataclass(frozen=True)
class Definition:
    name: str
    priority: int
    commands: dict[str, tuple[str, Params]]  # resource -> (command, params)


class UnknownExpression(KeyError):
    """A request names an expression the table does not define."""


class ExpressionTable:
    """Expression definitions: ``{name: {priority, commands: {resource: {command, params}}}}``.

    A request's params override the definition's params of the same name (e.g. the
    ``rate`` of ``breathe``); ``ask_for_<stimulus>`` matches every ``ask_for_*`` name.
    """

    def __init__(
        self, definitions: Mapping[str, Mapping[str, Any]] | None = None, phrases: Mapping[str, str] | None = None
    ) -> None:
        self.phrases = {**DEFAULT_PHRASES, **(phrases or {})}
        self._defs: dict[str, Definition] = {}
        self._patterns: dict[str, Definition] = {}  # prefix -> definition
        for name, spec in (DEFAULT_DEFINITIONS if definitions is None else definitions).items():
            commands = {}
            for res, cmd in (spec.get("commands") or {}).items():
                if res not in RESOURCES:
                    raise ValueError(f"expression {name!r}: unknown resource {res!r}; known: {list(RESOURCES)}")
                if not isinstance(cmd, Mapping) or not isinstance(cmd.get("command"), str):
                    raise ValueError(f"expression {name!r}: resource {res!r} needs a `command` string")
                commands[res] = (cmd["command"], dict(cmd.get("params") or {}))
            if not commands:
                raise ValueError(f"expression {name!r} drives no resource")
            d = Definition(name, int(spec.get("priority", 0)), commands)
            if "<" in name:
                self._patterns[name.split("<", 1)[0]] = d
            else:
                self._defs[name] = d

    def __contains__(self, name: str) -> bool:
        try:
            self.lookup(name)
        except UnknownExpression:
            return False
        return True

    def lookup(self, name: str) -> tuple[Definition, dict[str, str]]:
        """The definition of ``name`` and the pattern fields it filled (``stimulus``)."""
        if name in self._defs:
            return self._defs[name], {}
        for prefix, d in self._patterns.items():
            if name.startswith(prefix) and len(name) > len(prefix):
                stim = name[len(prefix) :]
                return d, {"stimulus": stim, "phrase": self.phrases.get(stim, f"Can I have some {stim}?")}
        raise UnknownExpression(name)

    def commands(self, name: str, params: Mapping[str, Any] | None = None) -> dict[str, tuple[str, Params]]:
        """resource -> (command, params) for a request of ``name`` with ``params``."""
        d, fields = self.lookup(name)
        params = params or {}
        out = {}
        for res, (command, base) in d.commands.items():
            merged: Params = {}
            for k, v in base.items():
                v = params.get(k, v)
                merged[k] = v.format(**fields) if isinstance(v, str) and fields else v
            out[res] = (command, merged)
        return out

    def rest(self, resource: str) -> tuple[str, Params]:
        """The command that puts ``resource`` at rest."""
        idle = self._defs.get("idle")
        if idle and resource in idle.commands:
            command, params = idle.commands[resource]
            return command, dict(params)
        return "stop", {}


@dataclass
class Active:
    """An expression holding some resources."""

    name: str
    source: str
    priority: int
    start: float
    end: float
    params: dict[str, Any] = field(default_factory=dict)
    resources: set[str] = field(default_factory=set)


class ResourceArbiter:
    """Which expression drives each resource.

    ``request(...)`` and ``expire(now)`` return the commands to publish, in resource
    order of the definition; ``holders()`` is the current assignment (for tests, logs).
    ``dropped`` counts requests refused for a busy resource or an unknown name.

    Rules (robot time ``now`` in seconds, from the requests' ``t`` and the clock's ticks):

    - an expression holds every resource of its definition from ``t`` until
      ``t + duration`` (it expires when ``now >= t + duration``);
    - its priority is ``max(request.priority, definition.priority)``: the table's priority
      is a floor, so an action that leaves ``priority`` at the schema default still wins
      over spontaneous liveliness expressions;
    - a request is *all or nothing*: if any resource it needs is held by an expression of
      higher priority, the request is **dropped** (not queued: spontaneous expressions and
      the actions' requests are re-sent while they matter, and a queued blink or an old
      question would be played too late to mean anything);
    - otherwise it pre-empts whatever holds its resources with lower or equal priority
      (equal priority: the newer wins); a pre-empted expression loses only the shared
      resources and keeps its others until it expires;
    - a request identical to the one that holds its resources (same name, source and
      params) only extends the hold: nothing is re-sent, so an action that repeats its
      expression every step does not restart its sound every step;
    - a resource that becomes free (expiry) is sent its rest command (the ``idle``
      definition's command for that resource, ``stop`` if it has none).
    """

    def __init__(self, table: ExpressionTable) -> None:
        self.table = table
        self.active: dict[str, Active] = {}  # resource -> holder
        self.now = 0.0
        self.dropped = 0
        self.unknown: set[str] = set()

    def holders(self) -> dict[str, str]:
        return {res: a.name for res, a in sorted(self.active.items())}

    def request(
        self, name: str, source: str, priority: int, duration: float, t: float, params: Mapping[str, Any] | None = None
    ) -> list[Command]:
        params = dict(params or {})
        try:
            d, _ = self.table.lookup(name)
        except UnknownExpression:
            self.dropped += 1
            if len(self.unknown) < 64:  # invented names must not grow memory
                self.unknown.add(name)
            return []
        self.now = max(self.now, t)
        end = t + duration
        resources = set(d.commands)
        holders = {id(a): a for res, a in self.active.items() if res in resources}
        # a repeat of the expression that holds exactly these resources: extend its hold
        if len(holders) == 1:
            (a,) = holders.values()
            if (
                (a.name, a.source, a.params) == (name, source, params)
                and a.resources == resources
                and a.end >= self.now
            ):
                a.end = max(a.end, end)
                return []
        out = self.expire(self.now)
        if end <= self.now:  # already over when it arrived
            self.dropped += 1
            return out
        prio = max(priority, d.priority)
        if any(a.priority > prio for res, a in self.active.items() if res in resources):
            self.dropped += 1
            return out
        new = Active(name, source, prio, t, end, params, set(resources))
        for res, (command, cparams) in self.table.commands(name, params).items():
            old = self.active.get(res)
            if old is not None:
                old.resources.discard(res)
            self.active[res] = new
            out.append(Command(res, command, cparams, name))
        return out

    def expire(self, now: float) -> list[Command]:
        """Free the resources of every expression over at ``now``; their rest commands."""
        self.now = max(self.now, now)
        out = []
        for res in sorted((r for r, a in self.active.items() if a.end <= self.now), key=RESOURCES.index):
            del self.active[res]
            command, params = self.table.rest(res)
            out.append(Command(res, command, params, None))
        return out
