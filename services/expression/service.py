"""The expression manager service: the bus shell around :mod:`.arbitration`."""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

from pydantic import Field

from minibus.bus.schemas import ActuatorCommand, Expression, Tick
from minibus.errors import ConfigError
from minibus.service import Phase, Pub, QoS, Service, ServiceConfig, Sub, derived

from .logic import DEFAULT_DEFINITIONS, DEFAULT_PHRASES, Command, ExpressionTable, ResourceArbiter

#: the expression of an action of the processes the definitions do not name
ACTION_DEFAULT: dict[str, Any] = {
    "priority": 50,
    "commands": {"eyes": {"command": "show", "params": {"emotion": "happy"}}},
}


class ExpressionConfig(ServiceConfig):
    definitions: dict[str, dict[str, Any]] = Field(
        default_factory=lambda: {k: dict(v) for k, v in DEFAULT_DEFINITIONS.items()},
        description="{name: {priority, commands: {resource: {command, params}}}}; replaces the defaults",
    )
    extra_definitions: dict[str, dict[str, Any]] = Field(
        default_factory=dict, description="definitions added to (or replacing entries of) `definitions`"
    )
    phrases: dict[str, str] = Field(
        default_factory=lambda: dict(DEFAULT_PHRASES), description="what Mini says in ask_for_<stimulus>, per stimulus"
    )
    #: the processes' actions (one with no definition gets the default one), each
    #: process's ``expression`` (action -> definition) and ``ask`` (stimulus -> phrase)
    actions: tuple[str, ...] = derived((), "the processes' actions")
    expressions: Mapping[str, Mapping[str, Any]] = derived(None, factory=dict, description="action -> its expression")
    asks: Mapping[str, str] = derived(None, factory=dict, description="stimulus -> what Mini says asking for it")

    @classmethod
    def from_spec(cls, spec, params) -> ExpressionConfig:
        config = super().from_spec(spec, params)
        actions = tuple(spec.model.action_names) if spec.model is not None else ()
        return config.model_copy(
            update={
                "actions": actions,
                "expressions": MappingProxyType(dict(spec.expressions)),
                "asks": MappingProxyType(dict(spec.asks)),
            }
        )


class ExpressionManager(Service):
    """Expression manager (paper §3.2): sequences the actuators for requested expressions.

    Purpose: turns each ``Expression`` request into ``ActuatorCommand``s on the
    resources of its definition (leds, eyes, speaker, motors) and resolves conflicts
    between requests by priority (rules: :mod:`services.expression.logic`; a
    lower-priority request for a busy resource is dropped, not queued).

    Subscribes: ``expression`` (FIFO, every request in arrival order); clock ticks of
    its phase (EXPRESS) to expire expressions whose duration is over (robot time).

    Publishes: ``actuator/<kind>`` ``ActuatorCommand`` when a resource is given to an
    expression (``expression=<name>``) and the resource's rest command when it becomes
    free (``expression=None``).

    State: the holder of each resource (name, source, priority, hold end). Not stepped:
    it never delays the clock; a restart forgets the holders and the next requests
    take the resources again.

    Failure behaviour: an invalid ``definitions`` param is a ``ConfigError`` at
    construction; a request for an unknown expression is dropped, logged once per name
    (``unknown_expression``) and counted in ``ResourceArbiter.dropped``.
    """

    Config = ExpressionConfig
    phase = Phase.EXPRESS  # ticked to expire expressions, never waited for

    def __init__(self, ctx) -> None:
        super().__init__(ctx)
        try:
            # an action of the processes with no definition shows it is happy doing it; what
            # Mini says asking for a stimulus: the process's `ask`, else these params'
            actions = {a: self.config.expressions.get(a, ACTION_DEFAULT) for a in self.config.actions}
            table = ExpressionTable(
                {**actions, **self.config.definitions, **self.config.extra_definitions},
                {**self.config.phrases, **self.config.asks},
            )
        except (ValueError, TypeError, AttributeError) as exc:
            raise ConfigError(f"service {ctx.name!r}: invalid expression definitions: {exc}") from None
        self.arbiter = ResourceArbiter(table)

    def publications(self) -> list[Pub]:
        return [Pub(self.keys.actuator("*"), ActuatorCommand)]

    def subscriptions(self) -> list[Sub]:
        return [Sub(self.keys.expression(), Expression, self.on_expression, QoS.COMMANDS)]

    def on_expression(self, msg: Expression) -> None:
        known = set(self.arbiter.unknown)
        commands = self.arbiter.request(msg.name, msg.source, msg.priority, msg.duration, msg.t, msg.params)
        if msg.name in self.arbiter.unknown and msg.name not in known:
            self.log.warning("unknown_expression", expression=msg.name, source=msg.source)
        self._send(commands)

    def on_tick(self, tick: Tick) -> None:
        self._send(self.arbiter.expire(tick.t))

    def _send(self, commands: list[Command]) -> None:
        for c in commands:
            self.publish(
                self.keys.actuator(c.kind),
                ActuatorCommand(
                    kind=c.kind, command=c.command, params=c.params, expression=c.expression, t=self.arbiter.now
                ),
            )
