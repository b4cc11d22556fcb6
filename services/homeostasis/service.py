"""Homeostasis clock service: the robot's internal processes, deficits and well-being.

Purpose
    Owns the internal processes of docs/model.md §1 (:class:`minibus.model.homeostasis.Homeostasis`)
    and advances them once per step, in phase PERCEIVE (see :class:`HomeostasisService`).
Subscribes
    ``action/*/status`` (FIFO): the action running in the previous step, whose reported
    effect (deficit -> amount) is applied in this one (instead of that process's drift).
Publishes
    ``homeostasis/state`` every step (deficits, well-being, the reductions Δd applied).
State
    The current value of every process; at start the ``initial`` param (deficit -> value)
    or the config's ``homeostasis.initial_deficit``.
Failure
    Statuses of unknown actions are rejected by the bus layer (vocabulary)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydantic import Field

from minibus.bus.schemas import ActionStatus, HomeostasisState, Tick
from minibus.model.config import HomeostasisParams, ProcessNames, ProcessSpec
from minibus.model.homeostasis import Homeostasis
from minibus.service import Phase, Pub, QoS, Service, ServiceConfig, Sub, derived


@dataclass(frozen=True)
class HomeostasisSettings(ProcessNames):
    """What the homeostasis model reads of the robot spec: the processes (deficit, ideal,
    rate, effect, action) and the ``homeostasis`` params."""

    processes: tuple[ProcessSpec, ...]
    homeostasis: HomeostasisParams


class HomeostasisConfig(ServiceConfig):
    initial: dict[str, float] = Field(default_factory=dict, description="deficit name -> initial deficit")
    settings: HomeostasisSettings | None = derived(None, "the processes and the homeostasis params")

    @classmethod
    def from_spec(cls, spec, params) -> HomeostasisConfig:
        config = super().from_spec(spec, params)
        m = spec.require_model()
        unknown = set(config.initial) - set(m.deficit_names)
        if unknown:
            raise ValueError("initial", f"unknown deficits {sorted(unknown)}; known: {m.deficit_names}")
        return config.model_copy(
            update={"settings": HomeostasisSettings(processes=tuple(m.processes), homeostasis=m.homeostasis)}
        )


class HomeostasisService(Service):
    """Advances the internal processes once per step.

    Its ``homeostasis/state`` carries the deficits before and after the step, well-being,
    the active deficits, the reductions Δd applied and by which action.

    It works in phase PERCEIVE, beside perception: it needs nothing perceived in this step
    (only the previous step's actions), and the clock then waits for one phase less.
    """

    Config = HomeostasisConfig
    phase = Phase.PERCEIVE

    def __init__(self, ctx) -> None:
        super().__init__(ctx)
        self.settings = self.config.settings
        self.model = Homeostasis(self.settings)
        self.deficit_names = self.settings.deficit_names
        if self.config.initial:
            self.model.set_deficits(
                {self.settings.process_names[self.deficit_names.index(k)]: v for k, v in self.config.initial.items()}
            )
        self.status: dict[str, ActionStatus] = {}

    def publications(self) -> list[Pub]:
        return [Pub(self.keys.homeostasis_state(), HomeostasisState)]

    def subscriptions(self) -> list[Sub]:
        return [Sub(self.keys.action_status("*"), ActionStatus, self.on_status, QoS.COMMANDS)]

    def on_status(self, msg: ActionStatus) -> None:
        self.status[msg.action] = msg

    def running(self) -> str | None:
        running = [a for a in self.settings.action_names if a in self.status and self.status[a].state == "running"]
        return running[0] if running else None

    def on_tick(self, tick: Tick) -> None:
        action = self.running()
        effects = np.zeros(len(self.deficit_names))
        if action is not None:  # the effect the action reports (by default its configured one)
            for deficit, amount in self.status[action].effect.items():
                if deficit in self.deficit_names:
                    effects[self.deficit_names.index(deficit)] = max(0.0, amount)
        r = self.model.step(dt=tick.dt, effects=effects)
        names = self.deficit_names
        self.publish(
            self.keys.homeostasis_state(),
            HomeostasisState(
                step=tick.step,
                t=tick.t,
                deficits={n: float(d) for n, d in zip(names, r.deficits)},
                before={n: float(d) for n, d in zip(names, r.before)},
                wellbeing=min(100.0, max(0.0, self.model.wellbeing())),
                active=[n for n, a in zip(names, self.model.active()) if a],
                reductions={n: float(x) for n, x in zip(names, r.reduction) if x > 0},
                action=action,
            ),
        )
