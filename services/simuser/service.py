"""The simulated user service: the bus shell around :mod:`.policy`."""

from __future__ import annotations

from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field

from minibus.bus import Policy
from minibus.errors import ConfigError
from minibus.paths import resolve
from minibus.schemas import ActionStatus, Expression, Tick
from minibus.service import Phase, Service, Sub

from .policy import SimUser, load_scenario, senses_of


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
    (:class:`~services.simuser.policy.Scenario`); stimulus -> action: the robot config's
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

    Failure behaviour: a missing or invalid scenario, or a config without ``processes``,
    is a ``ConfigError`` on start. A request for a stimulus the robot does not know is
    ignored, logged once (``unknown_request``).
    """

    Params = SimUserParams
    stepped = True
    phase = Phase.WORLD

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
        spec = self.ctx.spec
        model = spec.require_model()
        actions = dict(zip(model.stimulus_names, model.action_names))
        scenario = load_scenario(self.scenario_path, set(actions))
        self.user = SimUser(scenario, actions, self.rng("world"), senses_of(spec.perceived.values()),
                            feedback_device=next(iter(spec.feedback_devices), None))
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
