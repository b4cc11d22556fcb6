"""Named topics for the CLI tools: a short name -> (key expression, message model).

``minibus echo dopamine`` subscribes to ``keys.dopamine("*")`` and decodes ``Dopamine``;
``sensor/<kind>`` and ``actuator/<kind>`` pick one device, ``sensor``/``actuator`` all.
Any other name is a key expression of the robot's catalog (:mod:`minibus.observe.catalog`),
by its path under the robot: ``mood`` for the key a service declares as ``keys.key("mood")``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Union

from minibus.bus import schemas as s
from minibus.bus.keys import Keys
from minibus.config.devices import sensor_models as builtin_sensor_models
from minibus.errors import UserError

if TYPE_CHECKING:
    from minibus.observe.catalog import Catalog

CatalogArg = Union["Catalog", Callable[[], "Catalog"], None]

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


def resolve(
    name: str, keys: Keys, sensors: dict[str, type[s.Message]] | None = None, catalog: CatalogArg = None
) -> tuple[str, type[s.Message]]:
    """Key expression and model of topic ``name`` (``sensor/rfid``, ``dopamine``, ...);
    ``sensors``: the config's sensor kinds and their readings (default: the built-in ones);
    ``catalog`` (or a function making it, called only for a name of none of those): the
    robot's keys, for a key of a service's own (``mood``)."""
    family, _, device = name.partition("/")
    if family == "sensor":
        sensors = sensors or builtin_sensor_models()
        if not device:
            raise UserError("say which sensor: " + ", ".join(f"sensor/{k}" for k in sensors))
        if device not in sensors:
            raise UserError(f"unknown sensor {device!r}; known: {', '.join(sensors)}")
        return keys.sensor(device), sensors[device]
    if family == "actuator" and device:
        return keys.actuator(device), s.ActuatorCommand
    if name in TOPICS:
        key, model, _ = TOPICS[name]
        return key(keys), model
    cat = catalog() if callable(catalog) else catalog
    hit = cat.named(name) if cat is not None else None
    if hit is None:
        own = cat.names(own=True) if cat is not None else []
        known = ", ".join([*TOPICS, "sensor/<kind>", "actuator/<kind>", *own])
        raise UserError(f"unknown topic {name!r}; known: {known}")
    return hit


def sensor_models(raw: dict) -> dict[str, type[s.Message]]:
    """The sensor kinds of a robot config (built-in and added under ``devices:``) and their readings."""
    from minibus.config.spec import spec_of

    return dict(sorted(builtin_sensor_models(spec_of(raw).registry.kinds).items()))


def schema(name: str, catalog: Catalog | None = None) -> type[s.Message]:
    """The message model called ``name`` (e.g. ``Stimulus``, or ``Mood`` of a service's own
    key) among those of ``catalog`` (default: the framework's), for ``minibus pub raw``."""
    if catalog is None:
        from minibus.observe.catalog import framework

        catalog = framework("x")
    models = catalog.models()
    if name not in models:
        raise UserError(f"unknown schema {name!r}; known: {', '.join(sorted(models))}")
    return models[name]
