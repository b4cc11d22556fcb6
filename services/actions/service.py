"""Action services: one service per action of the processes (sleep, eat, drink, play, ...).

Purpose
    Execute one action (params ``action``) when the arbiter says so: apply its effect
    through homeostasis, express it, ask for its stimulus while the arbiter ``wants`` it.
Subscribes
    ``action/<name>/command`` and ``decision`` (FIFO), ``homeostasis/state`` (latest).
Publishes
    ``action/<name>/status`` on each state change and every step while it runs (``effect``);
    ``expression`` requests: its own when it starts, ``ask_for_<stimulus>`` while wanted.
State
    The lifecycle (:mod:`services.actions.logic`). Phase VALUE, chained (:class:`ActionService`).
Failure
    Commands that do not fit the state (resume while idle) are ignored, counted in
    ``lifecycle.ignored``; unknown actions are refused at load (:class:`ActionConfig`)."""

from __future__ import annotations

from pydantic import Field

from minibus.bus.schemas import ActionCommand, ActionStatus, Decision, Expression, HomeostasisState
from minibus.service import Phase, Pub, QoS, Service, ServiceConfig, Sub, derived
from services.actions.logic import Lifecycle


class ActionConfig(ServiceConfig):
    action: str
    ask_every: float = Field(10.0, gt=0, description="seconds between two requests for the stimulus")
    ask_priority: int = Field(60, ge=0, le=100)
    priority: int = Field(50, ge=0, le=100, description="priority of the action's own expression")
    deficit: str = derived("", "its process's deficit")
    stimulus: str = derived("", "its process's stimulus")
    effect: float = derived(0.0, "its process's effect on the deficit, per step")

    @classmethod
    def from_spec(cls, spec, params) -> ActionConfig:
        config = super().from_spec(spec, params)
        model = spec.require_model()
        if config.action not in model.action_names:
            raise ValueError("action", f"unknown action {config.action!r}; known: {', '.join(model.action_names)}")
        p = model.processes[model.action_names.index(config.action)]
        return config.model_copy(update={"deficit": p.deficit, "stimulus": p.stimulus, "effect": p.effect})


class ActionService(Service):
    """Runs the action of params ``action``.

    A process's action gets its service from the robot spec when the config declares none
    (:mod:`minibus.config.spec`). Mini only asks for one thing at a time: the arbiter's
    ``wants``, for which this service requests ``ask_for_<stimulus>`` every ``ask_every``
    seconds. A status while it runs carries ``effect`` {deficit: amount}.

    Works in phase VALUE, chained: its step is the step's decision (``QoS.STEP``; the
    arbiter's commands come just before it), acknowledged once it has reported.
    """

    Config = ActionConfig
    phase = Phase.VALUE  # chained: its step is the step's decision (QoS.STEP)

    def __init__(self, ctx) -> None:
        super().__init__(ctx)
        c = self.config
        self.action, self.deficit, self.stimulus, self.effect = c.action, c.deficit, c.stimulus, c.effect
        self.lifecycle = Lifecycle()
        self.deficit_now = 100.0
        self.wanted = False
        self.last_ask: float | None = None
        self.started = 0
        self.reported: str | None = None

    def publications(self) -> list[Pub]:
        return [Pub(self.keys.action_status(self.action), ActionStatus), Pub(self.keys.expression(), Expression)]

    def subscriptions(self) -> list[Sub]:
        k = self.keys
        return [
            Sub(k.action_command(self.action), ActionCommand, self.on_command, QoS.COMMANDS),
            Sub(k.decision(), Decision, self.on_decision, QoS.STEP),  # in order: a preview must not replace the step's
            Sub(k.homeostasis_state(), HomeostasisState, self.on_homeostasis, QoS.STATE),
        ]

    def on_command(self, msg: ActionCommand) -> None:
        before = self.lifecycle.state
        if self.lifecycle.command(msg.command):
            self.log.info("action_" + msg.command, action=self.action, step=msg.step, was=before)
            if msg.command in ("start", "resume"):
                self.started += msg.command == "start"
                self.publish(
                    self.keys.expression(),
                    Expression(name=self.action, source=self.name, priority=self.config.priority, duration=60.0),
                )

    def on_decision(self, msg: Decision) -> None:
        """The step's decision (QoS.STEP: the step ends when this returns), or a preview."""
        self.wanted = msg.wants == self.action
        if not msg.preview:
            self.run_step(msg.step, msg.t)

    def on_homeostasis(self, msg: HomeostasisState) -> None:
        self.deficit_now = msg.deficits.get(self.deficit, self.deficit_now)

    def run_step(self, step: int, t: float) -> None:
        state = self.lifecycle.step(self.deficit_now)
        if state != self.reported or state == "running":
            effect = {self.deficit: self.effect} if state == "running" else {}
            self.publish(
                self.keys.action_status(self.action),
                ActionStatus(action=self.action, state=state, step=step, t=t, effect=effect),
            )
            self.reported = state
        if self.wanted and state == "idle":
            if self.last_ask is None or t - self.last_ask >= self.config.ask_every:
                self.last_ask = t
                self.publish(
                    self.keys.expression(),
                    Expression(
                        name=f"ask_for_{self.stimulus}",
                        source=self.name,
                        priority=self.config.ask_priority,
                        duration=5.0,
                        t=t,
                        params={"deficit": self.deficit},
                    ),
                )
        elif not self.wanted:
            self.last_ask = None
