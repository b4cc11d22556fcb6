"""The catalog: every key a robot publishes and its message model, from what services declare.

:func:`catalog` builds every enabled service of a validated robot spec without I/O
(:func:`minibus.run.runner.built_services`, as the ACL does) and returns key expression ->
model: the framework's own keys (:func:`minibus.bus.keys.builtin_models`: ticks, acks,
health, ..., a reading per device kind of the spec) and each service's ``publications()``.
A publication is a key expression or an object with ``key`` and ``model`` (``Pub``); one
without a model is a framework key, else found in the class's ``messages`` (relative key ->
model: the bridge until every service declares ``Pub``); one found nowhere has no model.
Two models on one key expression are a ConfigError. The recorder, ``echo``/``hz``/``pub``
and the live view read their schemas here (:meth:`Catalog.model_for` for concrete keys).
"""

from __future__ import annotations

from typing import Any, Iterable

import zenoh

from minibus.bus.keys import Keys, builtin_models
from minibus.bus.schemas import Message
from minibus.errors import ConfigError


class Catalog(dict[str, type[Message]]):
    """Key expression (full, ``mini/<robot>/...``) -> message model, for one robot."""

    def __init__(self, keys: Keys, models: dict[str, type[Message]], owners: dict[str, str] | None = None) -> None:
        super().__init__(models)
        self.keys = keys
        self.owners = dict(owners or {})  #: key expression -> the service declaring it (not the framework's)
        self._exprs = {k: zenoh.KeyExpr(k) for k in models}

    def model_for(self, key: str) -> type[Message] | None:
        """The model of a concrete key (``mini/<robot>/dopamine/eat`` -> ``Dopamine``): the
        entry equal to it, else the one whose expression includes it; None if none does."""
        if key in self:
            return self[key]
        try:
            concrete = zenoh.KeyExpr(key)
        except (zenoh.ZError, ValueError, TypeError):
            return None
        for expr, ke in self._exprs.items():
            if ke.includes(concrete):
                return self[expr]
        return None

    def named(self, name: str) -> tuple[str, type[Message]] | None:
        """The entry whose key expression under the robot is ``name`` (``mood``, ``dopamine/*``)."""
        key = f"{self.keys.prefix}/{name.strip('/')}"
        return (key, self[key]) if key in self else None

    def names(self, own: bool = False) -> list[str]:
        """Every entry's key expression relative to the robot (``own``: only those services
        declare beyond the framework's), sorted."""
        return sorted(self.keys.relative(k) for k in (self.owners if own else self))

    def models(self) -> dict[str, type[Message]]:
        """Every model the robot's keys carry, by class name."""
        return {m.__name__: m for m in self.values()}


def declared(service: Any) -> Iterable[tuple[str, type[Message] | None]]:
    """``(key expression, model or None)`` of each publication ``service`` declares."""
    bridge = getattr(type(service), "messages", None) or {}  # relative key -> model, until Pub
    for p in service.publications():
        key, model = getattr(p, "key", p), getattr(p, "model", None)
        if model is None:
            model = bridge.get(service.keys.relative(key))
        yield key, model


def catalog(spec: Any) -> Catalog:
    """The :class:`Catalog` of a validated robot spec (:class:`minibus.config.spec.RobotSpec`)."""
    from minibus.run.runner import built_services

    keys = Keys(spec.runtime.robot_id)
    registry = spec.registry
    builtin = builtin_models(keys, {k: registry.kinds[k].reading for k in registry.sensors()})
    models = dict(builtin)
    owner: dict[str, str] = {}
    for name, service in built_services(spec).items():
        for key, model in declared(service):
            ke = zenoh.KeyExpr(key)
            framework = {m for k, m in builtin.items() if zenoh.KeyExpr(k).intersects(ke)}
            if model is None or (framework and all(issubclass(m, model) for m in framework)):
                continue  # a framework key (or a key without a model: recorded without a schema)
            theirs = next(iter(framework), None) or (models[key] if key in models else None)
            if theirs is not None and theirs is not model:
                by = f"service {owner[key]!r}" if key in owner and not framework else "the framework"
                raise ConfigError(f"service {name!r}: {keys.relative(key)} carries {theirs.__name__} "
                                  f"(declared by {by}), not {model.__name__}")
            models[key], owner[key] = model, name
    return Catalog(keys, models, owner)


def framework(robot_id: str) -> Catalog:
    """The framework's keys alone (the built-in device kinds), for a robot without a config."""
    from minibus.config.devices import sensor_models

    keys = Keys(robot_id)
    return Catalog(keys, builtin_models(keys, sensor_models()))


def catalog_of(raw: dict[str, Any]) -> Catalog:
    """The catalog of a raw robot config (validated once: :func:`minibus.config.spec.spec_of`)."""
    from minibus.config.spec import spec_of

    return catalog(spec_of(raw))
