"""The simulated user service: the bus shell around :mod:`.policy`."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Mapping

from pydantic import BaseModel, ConfigDict, Field

from minibus.bus import Policy
from minibus.errors import ConfigError
from minibus.config.paths import resolve
from minibus.bus.schemas import ActionStatus, Expression, Tick
from minibus.service import Phase, Service, Sub

from .logic import Sense, SimUser, load_scenario, senses_of


@dataclass(frozen=True)
class SimUserSettings:
    """What the simulated user takes from the robot spec: which action each stimulus
    enables (stimulus -> action, in process order), how each stimulus is made present
    (its device and tag/gesture) and the device its touches are felt on (feedback)."""

    actions: Mapping[str, str]
    senses: Mapping[str, Sense]
    feedback_device: str | None


class SimUserParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    scenario: str = Field("config/scenarios/cooperative.yaml",
                          description="scenario file, relative to the repo root or absolute")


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

    Params = SimUserParams
    Settings = SimUserSettings
    stepped = True
    phase = Phase.WORLD

    @classmethod
    def narrow(cls, spec, params: SimUserParams) -> SimUserSettings:
        model = spec.require_model()
        return SimUserSettings(actions=MappingProxyType(dict(zip(model.stimulus_names, model.action_names))),
                               senses=MappingProxyType(senses_of(spec.perceived.values())),
                               feedback_device=next(iter(spec.feedback_devices), None))

    def __init__(self, ctx) -> None:
        super().__init__(ctx)
        path = Path(self.params.scenario)
        self.scenario_path = resolve(path)
        self.user: SimUser | None = None

    def publications(self) -> list[str]:
        return [self.keys.mock("*")]

    def subscriptions(self) -> list[Sub]:
        return [Sub(self.keys.expression(), Expression, self.on_expression),
                Sub(self.keys.action_status("*"), ActionStatus, self.on_status, Policy.FIFO)]

    @classmethod
    def config_problems(cls, params: "SimUserParams", spec) -> list[tuple[str, str]]:
        model = spec.model
        if model is None:
            return []
        try:
            load_scenario(resolve(Path(params.scenario)), set(model.stimulus_names))
        except ConfigError as exc:
            return [("scenario", str(exc))]
        return []

    async def on_start(self) -> None:
        s = self.settings
        scenario = load_scenario(self.scenario_path, set(s.actions))
        self.user = SimUser(scenario, dict(s.actions), self.rng("world"), dict(s.senses),
                            feedback_device=s.feedback_device)
        self.log.info("scenario_loaded", scenario=str(self.scenario_path), attitude=scenario.attitude,
                      brings=scenario.brings)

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
