"""The idle-motion manager service: the bus shell around :mod:`.policy`."""

from __future__ import annotations

from dataclasses import dataclass

from minibus.bus import Policy
from minibus.bus.schemas import Decision, Expression, HomeostasisState, Tick
from minibus.service import Phase, Service, Sub

from .logic import IdleMotion, IdleMotionSettings


@dataclass(frozen=True)
class IdleMotionSpecSettings:
    """What the idle-motion manager takes from the robot spec: its ``sleep_action``,
    checked to be one of the processes' actions (None: Mini never sleeps)."""

    sleep_action: str | None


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

    Params = IdleMotionSettings
    Settings = IdleMotionSpecSettings
    stepped = False
    phase = Phase.EXPRESS

    @classmethod
    def narrow(cls, spec, params: IdleMotionSettings) -> IdleMotionSpecSettings:
        actions = spec.model.action_names if spec.model is not None else []
        if params.sleep_action is not None and params.sleep_action not in actions:
            raise ValueError(f"sleep_action {params.sleep_action!r} is not an action of the processes "
                             f"({', '.join(actions) or 'none'})")
        return IdleMotionSpecSettings(params.sleep_action)

    def __init__(self, ctx) -> None:
        super().__init__(ctx)
        self.policy = IdleMotion(self.params, self.rng("blink"))  # its params are the policy's settings
        self.state: HomeostasisState | None = None
        self.decision: Decision | None = None

    def publications(self) -> list[str]:
        return [self.keys.expression()]

    def subscriptions(self) -> list[Sub]:
        return [Sub(self.keys.homeostasis_state(), HomeostasisState, self.on_state, Policy.LATEST),
                Sub(self.keys.decision(), Decision, self.on_decision, Policy.LATEST)]

    def on_state(self, msg: HomeostasisState) -> None:
        self.state = msg

    def on_decision(self, msg: Decision) -> None:
        self.decision = msg

    @property
    def sleeping(self) -> bool:
        action = self.settings.sleep_action
        if action is None:
            return False
        if self.decision is not None:
            return self.decision.action == action
        return self.state is not None and self.state.action == action

    def on_tick(self, tick: Tick) -> None:
        deficits = self.state.deficits if self.state is not None else {}
        for req in self.policy.step(tick.t, deficits, self.sleeping, tick.dt):
            self.publish(self.keys.expression(), Expression(
                name=req.name, source=self.name, priority=self.params.priority, duration=req.duration,
                params=req.params, t=tick.t))
