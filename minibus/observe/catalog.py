"""The catalog: every key a robot publishes and its message model, from what services declare.

:func:`catalog` builds every enabled service of a validated robot spec without I/O
(:func:`minibus.run.runner.built_services`, as the ACL does) and returns key expression ->
model: the framework's own keys (:func:`minibus.bus.keys.builtin_models`: ticks, acks,
health, ..., a reading per device kind of the spec) and each service's ``Pub(key, Model)``.
A Pub on a framework key keeps the framework's model of each concrete key its expression
covers (``mock/*`` declared as the base ``Message``, or a union of readings, is recorded
per device kind with that kind's reading), and its model must admit each of them. A Pub
on a key of the service's own adds its model (a union has no one schema there: recorded
without one). Two models on one key expression are a ConfigError. The recorder,
``echo``/``hz``/``pub`` and the live view read their schemas here (:meth:`Catalog.model_for`
for concrete keys).
"""

from __future__ import annotations

import types
import typing
from collections.abc import Iterable
from typing import Any

import zenoh

from minibus.bus.keys import Keys, builtin_models
from minibus.bus.schemas import Message
from minibus.config.devices import sensor_models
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


def declared(service: Any) -> Iterable[tuple[str, tuple[type[Message], ...]]]:
    """``(key expression, models)`` of each ``Pub`` ``service`` declares: the Pub's model,
    or each member of a union (``LightReading | TouchReading``)."""
    for p in service.publications():
        yield p.key, _members(p.model)


def _members(model: Any) -> tuple[type[Message], ...]:
    if typing.get_origin(model) in (typing.Union, types.UnionType):
        return tuple(typing.get_args(model))
    return (model,)


def _name(members: tuple[type[Message], ...]) -> str:
    return " | ".join(m.__name__ for m in members)


def catalog(spec: Any) -> Catalog:
    """The :class:`Catalog` of a validated robot spec (:class:`minibus.config.spec.RobotSpec`)."""
    from minibus.run.runner import built_services

    keys = Keys(spec.runtime.robot_id)
    builtin = builtin_models(keys, sensor_models(spec.registry.kinds))
    models = dict(builtin)
    owner: dict[str, str] = {}
    for name, service in built_services(spec).items():
        for key, members in declared(service):
            ke = zenoh.KeyExpr(key)
            framework = {k: m for k, m in builtin.items() if zenoh.KeyExpr(k).intersects(ke)}
            if framework:  # the framework's keys: each concrete key keeps its own model
                wrong = next((m for m in framework.values() if not any(issubclass(m, b) for b in members)), None)
                if wrong is not None:
                    raise ConfigError(
                        f"service {name!r}: {keys.relative(key)} carries {wrong.__name__} "
                        f"(declared by the framework), not {_name(members)}"
                    )
                continue
            if len(members) != 1:
                continue  # a union on a key of its own: no one schema, recorded without one
            (model,) = members
            theirs = models.get(key)
            if theirs is not None and theirs is not model:
                raise ConfigError(
                    f"service {name!r}: {keys.relative(key)} carries {theirs.__name__} "
                    f"(declared by service {owner[key]!r}), not {model.__name__}"
                )
            models[key], owner[key] = model, name
    return Catalog(keys, models, owner)


def framework(robot_id: str) -> Catalog:
    """The framework's keys alone (the built-in device kinds), for a robot without a config."""
    keys = Keys(robot_id)
    return Catalog(keys, builtin_models(keys, sensor_models()))


def catalog_of(raw: dict[str, Any]) -> Catalog:
    """The catalog of a raw robot config (validated once: :func:`minibus.config.spec.spec_of`)."""
    from minibus.config.spec import spec_of

    return catalog(spec_of(raw))
