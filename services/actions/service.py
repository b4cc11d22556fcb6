"""Action services: one service per action of the processes (sleep, eat, drink, play, ...).

A process's action gets its service from the robot spec when the config declares none
(:mod:`minibus.config.spec`).

Purpose
    Execute one action (params ``action``) when the arbiter says so, apply its effect
    through homeostasis, express it, and ask the user for its stimulus when the arbiter
    wants it (Mini only asks for one thing at a time: the arbiter's ``wants``).
Subscribes
    ``action/<name>/command`` and ``decision`` (FIFO), ``homeostasis/state`` (latest).
Publishes
    ``action/<name>/status`` when its state changes, and every step while it runs, with
    ``effect`` {deficit: amount}; ``expression`` requests: the action's own expression when it starts,
    ``ask_for_<stimulus>`` every ``ask_every`` seconds while it is wanted.
State
    The lifecycle (:mod:`services.actions.logic`). Works in phase VALUE: its step is the
    step's decision (the arbiter's commands come just before it); it acknowledges once
    it has reported.
Failure
    Commands that do not fit the state (resume while idle) are ignored and counted in
    ``lifecycle.ignored``.
"""

from __future__ import annotations

from dataclasses import dataclass

from pydantic import BaseModel, ConfigDict, Field

from minibus.bus.schemas import ActionCommand, ActionStatus, Decision, Expression, HomeostasisState, Tick
from minibus.bus import Policy
from minibus.service import Phase, Service, Sub
from services.actions.logic import Lifecycle


@dataclass(frozen=True)
class ActionSettings:
    """What an action service takes from the robot spec: its process's names and effect."""

    action: str
    deficit: str
    stimulus: str
    effect: float


class ActionParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    action: str
    ask_every: float = Field(10.0, gt=0, description="seconds between two requests for the stimulus")
    ask_priority: int = Field(60, ge=0, le=100)
    priority: int = Field(50, ge=0, le=100, description="priority of the action's own expression")


class ActionService(Service):
    Params = ActionParams
    Settings = ActionSettings
    spec_role = "action"
    stepped = True
    phase = Phase.VALUE
    ack_after_tick = False

    @classmethod
    def narrow(cls, spec, params: ActionParams) -> ActionSettings:
        cfg = spec.require_model()
        if params.action not in cfg.action_names:
            raise ValueError(f"unknown action {params.action!r}; known: {', '.join(cfg.action_names)}")
        p = cfg.processes[cfg.action_names.index(params.action)]
        return ActionSettings(action=p.action, deficit=p.deficit, stimulus=p.stimulus, effect=p.effect)

    def __init__(self, ctx) -> None:
        super().__init__(ctx)
        s = self.settings
        self.action, self.deficit, self.stimulus, self.effect = s.action, s.deficit, s.stimulus, s.effect
        self.lifecycle = Lifecycle()
        self.deficit_now = 100.0
        self.wanted = False
        self.last_ask: float | None = None
        self.started = 0
        self.reported: str | None = None

    def publications(self) -> list[str]:
        return [self.keys.action_status(self.action), self.keys.expression()]

    def subscriptions(self) -> list[Sub]:
        k = self.keys
        return [
            Sub(k.action_command(self.action), ActionCommand, self.on_command),
            Sub(k.decision(), Decision, self.on_decision),  # FIFO: a preview must not replace the step's
            Sub(k.homeostasis_state(), HomeostasisState, self.on_homeostasis, Policy.LATEST),
        ]

    def on_command(self, msg: ActionCommand) -> None:
        before = self.lifecycle.state
        if self.lifecycle.command(msg.command):
            self.log.info("action_" + msg.command, action=self.action, step=msg.step, was=before)
            if msg.command in ("start", "resume"):
                self.started += msg.command == "start"
                self.publish(self.keys.expression(), Expression(
                    name=self.action, source=self.name, priority=self.params.priority, duration=60.0))

    def on_decision(self, msg: Decision) -> None:
        if self.ahead_of_clock(msg.step):
            self.reject(self.keys.decision(), msg, f"step {msg.step} not ticked yet (at {self.last_step})")
            return
        self.wanted = msg.wants == self.action
        if msg.preview:
            return
        if msg.step > self.acked_step:
            self.run_step(msg.step, msg.t)
        self.ack(msg.step)

    def on_homeostasis(self, msg: HomeostasisState) -> None:
        self.deficit_now = msg.deficits.get(self.deficit, self.deficit_now)

    def on_tick(self, tick: Tick) -> None:
        """The step is the step's decision (on_decision)."""

    def run_step(self, step: int, t: float) -> None:
        state = self.lifecycle.step(self.deficit_now)
        if state != self.reported or state == "running":
            effect = {self.deficit: self.effect} if state == "running" else {}
            self.publish(self.keys.action_status(self.action), ActionStatus(
                action=self.action, state=state, step=step, t=t, effect=effect))
            self.reported = state
        if self.wanted and state == "idle":
            if self.last_ask is None or t - self.last_ask >= self.params.ask_every:
                self.last_ask = t
                self.publish(self.keys.expression(), Expression(
                    name=f"ask_for_{self.stimulus}", source=self.name, priority=self.params.ask_priority,
                    duration=5.0, t=t, params={"deficit": self.deficit}))
        elif not self.wanted:
            self.last_ask = None
