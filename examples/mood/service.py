"""Mood service: hears each step's decision and the homeostasis state, says a ``Mood``.

Subscribes ``homeostasis/state`` (the latest) and ``decision`` (``QoS.STEP``: the step's
decision ends this service's step); publishes ``mood`` (``self.keys.key("mood")``), a key
of its own, once per step. Works in phase VALUE, chained on the decision like the
actions, so the lock-stepped clock waits for its mood of every step. The valence is the
well-being (0..100) mapped onto -1..1, scaled by ``gain`` and clamped. Nothing under
``minibus/`` names it: the recorder, ``minibus echo mood``, ``view``, ``graph`` and the
ACL find the key and its model in ``publications()``.
"""

from __future__ import annotations

from examples.mood.messages import Mood
from minibus.bus.schemas import Decision, HomeostasisState
from minibus.service import Phase, Pub, QoS, Service, ServiceConfig, Sub


class MoodService(Service):
    class Config(ServiceConfig):  # its `params:` in the robot config
        gain: float = 1.0

    phase = Phase.VALUE  # chained: its step is the step's decision (QoS.STEP below)

    def __init__(self, ctx) -> None:
        super().__init__(ctx)
        self.wellbeing = 50.0
        self.last: Mood | None = None

    def subscriptions(self) -> list[Sub]:
        return [
            Sub(self.keys.decision(), Decision, self.on_decision, QoS.STEP),
            Sub(self.keys.homeostasis_state(), HomeostasisState, self.on_state, QoS.STATE),
        ]

    def publications(self) -> list[Pub]:
        return [Pub(self.keys.key("mood"), Mood)]

    def on_state(self, msg: HomeostasisState) -> None:
        self.wellbeing = msg.wellbeing

    def on_decision(self, msg: Decision) -> None:
        if msg.preview:  # a real-time preview between steps: not the step's decision
            return
        valence = max(-1.0, min(1.0, self.config.gain * (self.wellbeing / 50.0 - 1.0)))
        self.last = Mood(step=msg.step, t=msg.t, valence=valence, action=msg.action)
        self.publish(self.keys.key("mood"), self.last)

    def on_repeat(self, step: int) -> None:
        if self.last is not None and self.last.step == step:  # the clock re-sent the step
            self.publish(self.keys.key("mood"), self.last)
