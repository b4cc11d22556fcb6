"""Named topics for the CLI tools: a short name -> (key expression, message model).

``minibus echo dopamine`` subscribes to ``keys.dopamine("*")`` and decodes ``Dopamine``;
``sensor/<kind>`` and ``actuator/<kind>`` pick one device, ``sensor``/``actuator`` all.
"""

from __future__ import annotations

from typing import Callable

from minibus.bus import schemas as s
from minibus.config.devices import sensor_models
from minibus.errors import UserError
from minibus.bus.keys import Keys

TOPICS: dict[str, tuple[Callable[[Keys], str], type[s.Message], str]] = {
    "dopamine": (lambda k: k.dopamine("*"), s.Dopamine, "dopamine telemetry of every motivation"),
    "motivation": (lambda k: k.motivation(), s.Motivation, "motivation intensity of the candidates"),
    "decision": (lambda k: k.decision(), s.Decision, "the arbiter's decisions"),
    "homeostasis": (lambda k: k.homeostasis_state(), s.HomeostasisState, "deficits and well-being"),
    "stimulus": (lambda k: k.stimulus("*"), s.Stimulus, "stimulus onsets and offsets"),
    "perception": (lambda k: k.perception(), s.Perception, "every stimulus, once per step"),
    "feedback": (lambda k: k.feedback(), s.Feedback, "signed user rewards"),
    "expression": (lambda k: k.expression(), s.Expression, "expression requests"),
    "action": (lambda k: k.action_status("*"), s.ActionStatus, "actions' lifecycle and effects"),
    "command": (lambda k: k.action_command("*"), s.ActionCommand, "arbiter commands to actions"),
    "tick": (lambda k: k.clock_tick(), s.Tick, "clock ticks"),
    "health": (lambda k: k.health("*"), s.Health, "service heartbeats"),
    "actuator": (lambda k: k.actuator("*"), s.ActuatorCommand, "actuator commands"),
}


def resolve(name: str, keys: Keys, sensors: dict[str, type[s.Message]] | None = None) -> tuple[str, type[s.Message]]:
    """Key expression and model of topic ``name`` (``sensor/rfid``, ``dopamine``, ...);
    ``sensors``: the config's sensor kinds and their readings (default: the built-in ones)."""
    family, _, device = name.partition("/")
    if family == "sensor":
        sensors = sensors or sensor_models()
        if not device:
            raise UserError("say which sensor: " + ", ".join(f"sensor/{k}" for k in sensors))
        if device not in sensors:
            raise UserError(f"unknown sensor {device!r}; known: {', '.join(sensors)}")
        return keys.sensor(device), sensors[device]
    if family == "actuator" and device:
        return keys.actuator(device), s.ActuatorCommand
    if name not in TOPICS:
        known = ", ".join([*TOPICS, "sensor/<kind>", "actuator/<kind>"])
        raise UserError(f"unknown topic {name!r}; known: {known}")
    key, model, _ = TOPICS[name]
    return key(keys), model


def sensor_models(raw: dict) -> dict[str, type[s.Message]]:
    """The sensor kinds of a robot config (built-in and added under ``devices:``) and their readings."""
    from minibus.config.spec import spec_of

    reg = spec_of(raw).registry
    return {k: reg.kinds[k].reading for k in reg.sensors()}


def schema(name: str) -> type[s.Message]:
    """The message model called ``name`` (e.g. ``Stimulus``), for ``minibus pub raw``."""
    model = getattr(s, name, None)
    if not (isinstance(model, type) and issubclass(model, s.Message) and model is not s.Message):
        known = sorted(n for n, v in vars(s).items()
                       if isinstance(v, type) and issubclass(v, s.Message) and v is not s.Message)
        raise UserError(f"unknown schema {name!r}; known: {', '.join(known)}")
    return model
