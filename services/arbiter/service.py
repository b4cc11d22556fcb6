"""Arbiter service (decision-making, docs/model.md §7): chooses, starts, pauses, resumes, stops.

Purpose
    Turns the dopamine engine's motivations into one running action at a time.
Subscribes
    ``motivation`` (FIFO): every step's, and real-time previews between steps;
    ``action/*/status`` (FIFO): an action that finished on its own gives the floor back.
Publishes
    ``decision`` for every step's motivation (a preview only when the choice changes),
    ``action/<name>/command`` on each lifecycle change; phase VALUE (:class:`ArbiterService`).
State
    The running and paused actions (:mod:`services.arbiter.logic`), a seeded generator.
Failure
    Motivations naming unknown actions, or with a step the clock has not ticked, are
    rejected; previews beyond ``trust.preview_rate`` a second are rejected."""

from __future__ import annotations

from minibus.bus.schemas import ActionCommand, ActionStatus, Decision, Motivation
from minibus.service import Phase, Pub, QoS, Service, ServiceConfig, Sub, derived
from services.arbiter.logic import ArbiterLogic, ArbiterServiceParams, ArbiterSettings


class ArbiterConfig(ArbiterServiceParams, ServiceConfig):
    settings: ArbiterSettings | None = derived(None, "the model's arbiter params and the processes' names")

    @classmethod
    def from_spec(cls, spec, params) -> ArbiterConfig:
        config = super().from_spec(spec, params)
        return config.model_copy(update={"settings": ArbiterSettings.of(spec.require_model())})


class ArbiterService(Service):
    """Decides on every motivation (the lifecycle rules: :class:`~services.arbiter.logic.ArbiterLogic`).

    Works in phase VALUE, chained: its step is the step's motivation (``QoS.STEP``) and
    ends when it has published the decision, so dopamine, arbiter and actions share one
    phase. Previews beyond ``trust.preview_rate`` a second are rejected (the step's
    motivation still decides), so a flickering stimulus cannot thrash the actuators.
    Exploration draws from a generator seeded by the run's seed and this service's name.
    """

    Config = ArbiterConfig
    phase = Phase.VALUE  # chained: its step is the step's motivation (QoS.STEP)

    def __init__(self, ctx) -> None:
        super().__init__(ctx)
        self.logic = ArbiterLogic(self.config.settings, self.config)
        self.decisions: dict[str, int] = {}
        self.last_decision: Decision | None = None

    async def on_start(self) -> None:
        self.generator = self.rng("exploration")

    def publications(self) -> list[Pub]:
        return [Pub(self.keys.action_command("*"), ActionCommand), Pub(self.keys.decision(), Decision)]

    def subscriptions(self) -> list[Sub]:
        # previews beyond trust.preview_rate are refused: a flickering stimulus must not
        # thrash the actions (the step's motivation still decides)
        return [
            Sub(self.keys.motivation(), Motivation, self.on_motivation, QoS.STEP.limited("preview")),
            Sub(self.keys.action_status("*"), ActionStatus, self.on_status, QoS.COMMANDS),
        ]

    def on_status(self, msg: ActionStatus) -> None:
        if msg.action == self.logic.running and msg.state in ("finished", "idle", "stopped"):
            self.logic.running = None

    def on_repeat(self, step: int) -> None:
        """The step's motivation came again (the clock re-sent the step): the actions may
        not have had its decision."""
        if self.last_decision is not None and self.last_decision.step == step:
            self.publish(self.keys.decision(), self.last_decision)

    def on_motivation(self, msg: Motivation) -> None:
        """The step's motivation (QoS.STEP: the step ends when this returns), or a preview."""
        out = self.logic.decide(
            msg.t, msg.intensities, msg.candidates, msg.untried, msg.anticipation, msg.deficits, self.generator
        )
        for action, command in out.commands:
            self.publish(self.keys.action_command(action), ActionCommand(action=action, command=command, step=msg.step))
            if command == "start":
                self.decisions[action] = self.decisions.get(action, 0) + 1
        if not msg.preview or out.commands:
            decision = Decision(
                step=msg.step,
                t=msg.t,
                action=out.action,
                previous=out.previous,
                reason=out.reason,
                intensity=out.intensity,
                wants=out.wants,
                explored=out.explored,
                preview=msg.preview,
            )
            self.publish(self.keys.decision(), decision)
            if not msg.preview:
                self.last_decision = decision
