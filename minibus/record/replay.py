"""Proven replay: what a recording's inputs were, and whether a re-run reproduces it.

``minibus replay FILE --verify`` runs the recording's robot lock-stepped with the services
that bring the world in (:data:`INPUT_SERVICES`) replaced by one
(:class:`services.replay.ReplayInputs`) that publishes, in each step's SENSE phase, the
inputs :func:`plan_inputs` finds for that step; :func:`compare` then checks every
decision, dopamine and homeostasis message step by step.

Inputs are ``sensor/<kind>`` readings, ``user/profile``, and ``stimulus/<name>`` and
``feedback`` injected from outside (not made by perception). An input belongs to the step
whose consuming phase came after it (perception reads in PERCEIVE, the dopamine engine in
VALUE); one that came after that phase of step ``n`` belongs to ``n + 1``. A lock-stepped
re-run cannot reproduce real-time previews (``Decision.preview``): they are left out of the
comparison and counted; one that started an action between steps changes what follows,
and the comparison shows where. No bus here.
"""

from __future__ import annotations

import copy
import json
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from minibus.record.recording import Recorded

#: service classes whose output is an input of the recording, replaced in a replay
INPUT_SERVICES = ("services.simuser:SimulatedUser", "services.sensors:SensorService", "services.users:UserProfiles")
REPLAY_SERVICE = "services.replay:ReplayInputs"
#: the phase that consumes each input family (minibus.service.Phase: SENSE 1, PERCEIVE 2, VALUE 4)
CONSUMED_AT = {"sensor": 2, "stimulus": 2, "feedback": 4, "user": 4}
REPLAY_PHASE = 1
#: the outputs a replay must reproduce (key families under mini/<robot>/)
COMPARED = ("decision", "dopamine", "homeostasis")


def _rel(key: str) -> list[str]:
    return key.split("/")[2:]


def plan_inputs(
    messages: Iterable[Recorded], gestures: Iterable[str] = ("touch",)
) -> dict[int, list[tuple[str, bytes]]]:
    """step -> the inputs to publish in its SENSE phase, as (key relative to the robot,
    payload), in recorded order. ``gestures``: the devices whose readings perception answers
    with feedback (the robot spec's ``feedback_devices``)."""
    gestures = set(gestures)
    plan: dict[int, list[tuple[str, bytes]]] = {}
    step, phase = 0, -1  # before the first tick: step 0, before every phase
    touches = 0
    for m in messages:
        parts = _rel(m.key)
        if not parts:
            continue
        family = parts[0]
        if parts[:2] == ["clock", "tick"]:
            try:
                tick = json.loads(m.data)
                step, phase = int(tick["step"]), int(tick["phase"])
            except (ValueError, KeyError, TypeError):
                pass
            continue
        if family not in CONSUMED_AT:
            continue
        if family == "user" and parts[1:] != ["profile"]:
            continue
        if family == "sensor" and len(parts) == 2 and parts[1] in gestures:
            touches += 1
        if family == "stimulus" and _field(m, "source") == "perception":
            continue
        if family == "feedback" and touches > 0:
            touches -= 1  # perception's answer to a touch: the re-run makes it again
            continue
        at = step if phase < CONSUMED_AT[family] else step + 1
        plan.setdefault(at, []).append(("/".join(parts), m.data))
    return plan


def _field(m: Recorded, name: str) -> Any:
    try:
        return json.loads(m.data).get(name)
    except (ValueError, AttributeError):
        return None


def replay_config(raw: dict[str, Any], recording: str, endpoint: str) -> dict[str, Any]:
    """The recording's config with its input services replaced by the replay service, on
    an embedded router at ``endpoint``."""
    out = copy.deepcopy(raw)
    services = []
    for spec in out.get("services") or []:
        if isinstance(spec, dict) and spec.get("class") in INPUT_SERVICES:
            spec = {**spec, "enabled": False}
        services.append(spec)
    services.append({"name": "replay_inputs", "class": REPLAY_SERVICE, "params": {"file": recording}})
    out["services"] = services
    out["bus"] = {**(out.get("bus") or {}), "mode": "embedded", "endpoint": endpoint, "connect": [], "listen": []}
    return out


def is_compared(key: str) -> bool:
    parts = _rel(key)
    return bool(parts) and (parts[0] in ("decision", "dopamine") or parts == ["homeostasis", "state"])


@dataclass
class Outputs:
    """The compared messages of one run: (step, key relative to the robot) -> payloads."""

    by_step: dict[int, dict[str, list[dict]]] = field(default_factory=dict)
    previews: int = 0
    preview_decisions: list[tuple[int, str | None]] = field(default_factory=list)  #: (step, action)
    count: int = 0

    @classmethod
    def of(cls, messages: Iterable[Recorded], last_step: int | None = None) -> Outputs:
        out = cls()
        for m in messages:
            if not is_compared(m.key):
                continue
            try:
                data = json.loads(m.data)
                step = int(data["step"])
            except (ValueError, KeyError, TypeError):
                continue
            if data.get("preview"):
                out.previews += 1
                if "action" in data:
                    out.preview_decisions.append((step, data.get("action")))
                continue
            if last_step is not None and step > last_step:
                continue
            out.by_step.setdefault(step, {}).setdefault("/".join(_rel(m.key)), []).append(data)
            out.count += 1
        return out


@dataclass(frozen=True)
class Difference:
    step: int
    key: str
    what: str

    def __str__(self) -> str:
        return f"step {self.step}, {self.key}: {self.what}"


def _first_field(a: dict, b: dict) -> str:
    for name in list(a) + [k for k in b if k not in a]:
        if a.get(name, "<missing>") != b.get(name, "<missing>"):
            return f"{name} recorded {json.dumps(a.get(name))}, replayed {json.dumps(b.get(name))}"
    return "equal"


def compare(recorded: Outputs, replayed: Outputs) -> Difference | None:
    """The first (step, key) whose messages differ, or ``None`` when every one is identical."""
    for step in sorted(set(recorded.by_step) | set(replayed.by_step)):
        rec, rep = recorded.by_step.get(step, {}), replayed.by_step.get(step, {})
        for key in sorted(set(rec) | set(rep)):
            a, b = rec.get(key, []), rep.get(key, [])
            if a == b:
                continue
            if len(a) != len(b):
                for x, y in zip(a, b):
                    if x != y:
                        return Difference(step, key, _first_field(x, y))
                return Difference(step, key, f"{len(a)} message(s) recorded, {len(b)} replayed")
            for x, y in zip(a, b):
                if x != y:
                    return Difference(step, key, _first_field(x, y))
    return None
