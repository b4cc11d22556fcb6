"""The idle-motion manager service: the bus shell around :mod:`.policy`."""

from __future__ import annotations

from minibus.bus.schemas import Decision, Expression, HomeostasisState, Tick
from minibus.service import Phase, Pub, QoS, Service, ServiceConfig, Sub

from .logic import IdleMotion, IdleMotionSettings


class IdleMotionConfig(IdleMotionSettings, ServiceConfig):
    @classmethod
    def from_spec(cls, spec, params) -> IdleMotionConfig:
        config = super().from_spec(spec, params)
        actions = spec.model.action_names if spec.model is not None else []
        if config.sleep_action is not None and config.sleep_action not in actions:
            raise ValueError(
                f"sleep_action {config.sleep_action!r} is not an action of the processes "
                f"({', '.join(actions) or 'none'})"
            )
        return config


class IdleMotionManager(Service):
    """Idle-motion manager (the paper's liveliness manager, §3.2): spontaneous expressions
    that make Mini look alive (not Zenoh liveliness tokens, which every service declares).

    Purpose: blinks every ``blink_period`` s with seeded jitter (never while sleeping)
    and breathes (heart LEDs) at a rate that follows the state: slower when sleeping or
    when well-being is high, faster when a deficit is high (:mod:`.policy`).

    Subscribes: ``homeostasis/state`` and ``decision`` (LATEST: only the current state
    matters); clock ticks of its phase (EXPRESS). It is not stepped: the clock does not
    wait for it (what it expresses never feeds back into decisions), and its timing
    comes from the ticks' robot time, so its blinks are reproducible all the same.

    Publishes: ``expression`` ``Expression(name=blink|breathe, source=<name>,
    priority=<priority>, duration, params={rate} for breathe, t=tick.t)``.

    State: the next blink time, the last breathing rate sent, the latest state and
    decision. Sleeping means the latest decision's action (or, before any decision,
    the homeostasis state's action) is ``sleep_action`` (a process's action, config: the
    shipped robot's is ``sleep``; none, Mini never sleeps). The jitter comes from
    ``rng("blink")`` and times from the ticks' robot time, so blinks are reproducible.

    Failure behaviour: inconsistent params, or a ``sleep_action`` that is no process's
    action, are a ``ConfigError``; before any state has
    arrived it breathes calmly and blinks (no deficits known).
    """

    Config = IdleMotionConfig
    phase = Phase.EXPRESS  # never waited for: what it expresses never feeds back into decisions

    def __init__(self, ctx) -> None:
        super().__init__(ctx)
        self.policy = IdleMotion(self.config, self.rng("blink"))  # its params are the policy's settings
        self.state: HomeostasisState | None = None
        self.decision: Decision | None = None

    def publications(self) -> list[Pub]:
        return [Pub(self.keys.expression(), Expression)]

    def subscriptions(self) -> list[Sub]:
        return [
            Sub(self.keys.homeostasis_state(), HomeostasisState, self.on_state, QoS.STATE),
            Sub(self.keys.decision(), Decision, self.on_decision, QoS.STATE),
        ]

    def on_state(self, msg: HomeostasisState) -> None:
        self.state = msg

    def on_decision(self, msg: Decision) -> None:
        self.decision = msg

    @property
    def sleeping(self) -> bool:
        action = self.config.sleep_action
        if action is None:
            return False
        if self.decision is not None:
            return self.decision.action == action
        return self.state is not None and self.state.action == action

    def on_tick(self, tick: Tick) -> None:
        deficits = self.state.deficits if self.state is not None else {}
        for req in self.policy.step(tick.t, deficits, self.sleeping, tick.dt):
            self.publish(
                self.keys.expression(),
                Expression(
                    name=req.name,
                    source=self.name,
                    priority=self.config.priority,
                    duration=req.duration,
                    params=req.params,
                    t=tick.t,
                ),
            )
