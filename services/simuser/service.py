"""The simulated user service: the bus shell around :mod:`.policy`."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from types import MappingProxyType

from pydantic import Field

from minibus.bus.schemas import ActionStatus, Expression, Tick
from minibus.config.paths import resolve
from minibus.errors import ConfigError
from minibus.service import Phase, Pub, QoS, Service, ServiceConfig, Sub, derived

from .logic import Sense, SimUser, load_scenario, senses_of


class SimUserConfig(ServiceConfig):
    scenario: str = Field(
        "config/scenarios/cooperative.yaml", description="scenario file, relative to the repo root or absolute"
    )
    #: which action each stimulus enables (stimulus -> action, in process order), how each
    #: stimulus is made present (its device and tag/gesture) and the device its touches
    #: are felt on (feedback)
    actions: Mapping[str, str] = derived(None, factory=dict, description="stimulus -> action")
    senses: Mapping[str, Sense] = derived(None, factory=dict, description="stimulus -> how it is made present")
    feedback_device: str | None = derived(None, "the device touches are felt on")

    @classmethod
    def from_spec(cls, spec, params) -> SimUserConfig:
        config = super().from_spec(spec, params)
        model = spec.require_model()
        try:  # the scenario names stimuli of the robot: checked at load
            load_scenario(resolve(Path(config.scenario)), set(model.stimulus_names))
        except ConfigError as exc:
            raise ValueError("scenario", str(exc)) from None
        return config.model_copy(
            update={
                "actions": MappingProxyType(dict(zip(model.stimulus_names, model.action_names))),
                "senses": MappingProxyType(senses_of(spec.perceived.values())),
                "feedback_device": next(iter(spec.feedback_devices), None),
            }
        )


class SimulatedUser(Service):
    """The simulated user (mock side only): the person who answers Mini's requests.

    Purpose: lets the robot run without a lab (the paper's Fig. 8): when Mini asks for
    a stimulus (``ask_for_<stimulus>``) it brings it after a seeded random delay, takes
    it away when the action that used it ends (or after ``hold_max``), and while Mini
    plays it caresses (friendly) or hits (unfriendly) it. Behaviour: a scenario file
    (:class:`~services.simuser.logic.Scenario`); stimulus -> action: the robot config's
    ``processes``.

    Subscribes: ``expression`` (FIFO: every request), ``action/*/status`` (FIFO: every
    lifecycle change, in order); clock ticks of its phase (WORLD, stepped).

    Publishes: on its phase tick only, from what it heard before the tick, on
    ``mock/<device>`` of the device each stimulus is perceived by (the robot spec's
    bindings): ``RfidReading`` (tag, or ``None`` when taken away), ``CameraReading``,
    ``LightReading`` (dark / light level), ``TouchReading`` (a gesture stimulus, and
    the touches while Mini plays); the whole default world on its first tick.

    State: requests heard, pending deliveries (due times), stimuli in place, the latest
    state of each action; the generator ``rng("world")``.

    Failure behaviour: a config without ``processes`` is a ``ConfigError`` at
    construction, a missing or invalid scenario on start. A request for a stimulus the robot does not know is
    ignored, logged once (``unknown_request``).
    """

    Config = SimUserConfig
    phase = Phase.WORLD

    def __init__(self, ctx) -> None:
        super().__init__(ctx)
        path = Path(self.config.scenario)
        self.scenario_path = resolve(path)
        self.user: SimUser | None = None

    def publications(self) -> list[Pub]:
        from minibus.bus.schemas import Message

        return [Pub(self.keys.mock("*"), Message)]  # each device's own reading model

    def subscriptions(self) -> list[Sub]:
        return [
            Sub(self.keys.expression(), Expression, self.on_expression, QoS.COMMANDS),
            Sub(self.keys.action_status("*"), ActionStatus, self.on_status, QoS.COMMANDS),
        ]

    async def on_start(self) -> None:
        s = self.config
        scenario = load_scenario(self.scenario_path, set(s.actions))
        self.user = SimUser(
            scenario, dict(s.actions), self.rng("world"), dict(s.senses), feedback_device=s.feedback_device
        )
        self.log.info(
            "scenario_loaded", scenario=str(self.scenario_path), attitude=scenario.attitude, brings=scenario.brings
        )

    def on_expression(self, msg: Expression) -> None:
        if self.user is None:
            return
        ignored = set(self.user.ignored)
        self.user.heard_expression(msg.name, msg.t)
        for stimulus in self.user.ignored - ignored:
            self.log.warning("unknown_request", expression=msg.name, stimulus=stimulus)

    def on_status(self, msg: ActionStatus) -> None:
        if self.user is not None:
            self.user.heard_status(msg.action, msg.state)

    def on_tick(self, tick: Tick) -> None:
        for cmd in self.user.step(tick.t):
            self.publish(self.keys.mock(cmd.kind), cmd.reading)
            self.log.debug("world", device=cmd.kind, reading=cmd.reading.model_dump(exclude={"v"}))
