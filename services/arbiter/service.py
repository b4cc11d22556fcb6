"""Arbiter service (decision-making, docs/model.md §7): chooses, starts, pauses, resumes, stops.

Purpose
    Turns the dopamine engine's motivations into one running action at a time.
Subscribes
    ``motivation`` (FIFO): every step's, and real-time previews between steps;
    ``action/*/status`` (FIFO): an action that finished on its own gives the floor back.
Publishes
    ``decision`` for every step's motivation (a preview only when the choice changes),
    ``action/<name>/command`` on each lifecycle change. Works in phase VALUE: its step
    starts when the step's motivation arrives and ends when it has published the
    decision (then it acknowledges), so dopamine, arbiter and actions share one phase.
State
    The running and paused actions (:mod:`services.arbiter.logic`) and a seeded generator
    for exploration (the run's seed and this service's name).
Failure
    Motivations naming unknown actions, or with a step the clock has not ticked, are
    rejected; previews beyond ``trust.preview_rate`` a second are rejected (the step's
    motivation still decides), so a flickering stimulus cannot thrash the actuators.
"""

from __future__ import annotations

import time

from minibus.bus.schemas import ActionCommand, ActionStatus, Decision, Motivation, Tick
from minibus.service import Phase, Service, Sub
from minibus.bus.trust import RateLimiter
from services.arbiter.logic import ArbiterLogic, ArbiterServiceParams, ArbiterSettings


class ArbiterService(Service):
    Params = ArbiterServiceParams
    Settings = ArbiterSettings
    stepped = True
    phase = Phase.VALUE
    ack_after_tick = False

    @classmethod
    def narrow(cls, spec, params: ArbiterServiceParams) -> ArbiterSettings:
        return ArbiterSettings.of(spec.require_model())

    def __init__(self, ctx) -> None:
        super().__init__(ctx)
        self.logic = ArbiterLogic(self.settings, self.params)
        self.decisions: dict[str, int] = {}
        self.last_decision: Decision | None = None
        self.previews = RateLimiter(self.trust.preview_rate, self.trust.preview_burst, 1)

    async def on_start(self) -> None:
        self.generator = self.rng("exploration")

    def publications(self) -> list[str]:
        return [self.keys.action_command("*"), self.keys.decision()]

    def subscriptions(self) -> list[Sub]:
        return [Sub(self.keys.motivation(), Motivation, self.on_motivation),
                Sub(self.keys.action_status("*"), ActionStatus, self.on_status)]

    def on_status(self, msg: ActionStatus) -> None:
        if msg.action == self.logic.running and msg.state in ("finished", "idle", "stopped"):
            self.logic.running = None

    def on_motivation(self, msg: Motivation) -> None:
        if self.ahead_of_clock(msg.step):
            self.reject(self.keys.motivation(), msg, f"step {msg.step} not ticked yet (at {self.last_step})")
            return
        if msg.preview and not self.previews.allow("preview", time.monotonic()):
            # a flickering stimulus must not thrash the actions: the step's motivation decides
            self.reject(self.keys.motivation(), msg, f"previews over {self.trust.preview_rate:g}/s")
            return
        if not msg.preview and msg.step <= self.acked_step:  # the clock re-sent the step
            if self.last_decision is not None and self.last_decision.step == msg.step:
                self.publish(self.keys.decision(), self.last_decision)
            self.ack(msg.step)
            return
        out = self.logic.decide(msg.t, msg.intensities, msg.candidates, msg.untried, msg.anticipation,
                                msg.deficits, self.generator)
        for action, command in out.commands:
            self.publish(self.keys.action_command(action), ActionCommand(action=action, command=command,
                                                                         step=msg.step))
            if command == "start":
                self.decisions[action] = self.decisions.get(action, 0) + 1
        if not msg.preview or out.commands:
            decision = Decision(step=msg.step, t=msg.t, action=out.action, previous=out.previous,
                                reason=out.reason, intensity=out.intensity, wants=out.wants,
                                explored=out.explored, preview=msg.preview)
            self.publish(self.keys.decision(), decision)
            if not msg.preview:
                self.last_decision = decision
                self.ack(msg.step)

    def on_tick(self, tick: Tick) -> None:
        """The step is done when its motivation has been decided on (on_motivation)."""
