"""The arbiter's logic, bus-free: docs/model.md §7 choice plus the actions' lifecycle.

:class:`minibus.model.arbiter.Arbiter` picks the action (hysteresis, seeded exploration);
:class:`ArbiterLogic` turns successive choices into lifecycle commands (start, pause,
resume, stop) and into what Mini asks for (``wants``), by the rules of its docstring,
on the choice ``policy`` of its params (:class:`ArbiterServiceParams`).

    arb = ArbiterLogic(settings, params)   # ArbiterSettings (or the ModelConfig they are taken from)
    out = arb.decide(t, intensities, candidates, untried, anticipation, deficits, rng)
    out.action, out.commands [(action, "start"|"pause"|"resume"|"stop")], out.wants, out.explored

State: the running and the paused action (and when it was paused). Failure: none of its
own; params out of range are refused by :class:`ArbiterServiceParams`."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from minibus.model.arbiter import Arbiter
from minibus.model.config import ArbiterParams, ModelConfig


class ArbiterServiceParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    resume_window: float = Field(10.0, ge=0, description="seconds a paused action may resume")
    explore: bool = Field(True, description="seeded exploration (docs/model.md §7) on; off: always greedy")
    policy: Literal["motivation", "largest_deficit"] = Field(
        "motivation", description="choose on the model's motivations, or on the deficits (an oracle baseline)"
    )


@dataclass(frozen=True)
class ArbiterSettings:
    """What the arbiter takes from the robot spec: the ``arbiter`` params, the processes'
    action, stimulus and deficit names (in process order) and the activation threshold."""

    arbiter: ArbiterParams
    actions: tuple[str, ...]
    stimuli: tuple[str, ...]
    deficits: tuple[str, ...]
    threshold: float

    @classmethod
    def of(cls, model: ModelConfig) -> ArbiterSettings:
        return cls(
            arbiter=model.arbiter,
            actions=tuple(model.action_names),
            stimuli=tuple(model.stimulus_names),
            deficits=tuple(model.deficit_names),
            threshold=model.homeostasis.activation_threshold,
        )


@dataclass
class Outcome:
    action: str | None
    previous: str | None
    commands: list[tuple[str, str]] = field(default_factory=list)
    wants: str | None = None
    explored: bool = False
    intensity: float = 0.0
    reason: str = ""


class ArbiterLogic:
    """Successive choices to lifecycle commands and ``wants``.

    * another action wins: the running one is *stopped*; if it lost the floor because its
      stimulus disappeared it is *paused* instead, and *resumed* if it wins again within
      ``resume_window`` seconds (stopped after that); once its deficit has reached 0 it is
      not stopped: the action finishes on its own (status ``finished``);
    * idle with an active deficit: Mini *wants* the action with the highest anticipated
      motivation among those whose stimulus is missing (never one with a learned negative
      value), ties going to the larger deficit.

    ``policy`` says what the choice is made on: ``motivation`` (the default, the model's)
    or ``largest_deficit``, an oracle that needs no learning: a candidate's motivation is
    its own deficit (the same hysteresis margin, never exploring) and, idle, Mini wants the
    action of the largest active deficit whose stimulus is missing. It is the well-being
    experiment's oracle baseline (docs/model.md §8).
    """

    def __init__(self, settings: ArbiterSettings | ModelConfig, params: ArbiterServiceParams) -> None:
        if isinstance(settings, ModelConfig):
            settings = ArbiterSettings.of(settings)
        self.settings, self.params = settings, params
        self.model = Arbiter(settings.arbiter)
        self.actions = list(settings.actions)
        self.deficits = list(settings.deficits)
        self.threshold = settings.threshold
        self.running: str | None = None
        self.paused: str | None = None
        self.paused_at = 0.0

    def decide(
        self,
        t: float,
        intensities: dict[str, float],
        candidates: list[str],
        untried: list[str],
        anticipation: dict[str, float],
        deficits: dict[str, float],
        rng: np.random.Generator | None,
    ) -> Outcome:
        A = self.actions
        perceived = np.array([a in intensities for a in A])
        M = np.array([intensities.get(a, 0.0) for a in A])
        cand = np.array([a in candidates for a in A])
        d = np.array([deficits.get(x, 0.0) for x in self.deficits])
        tried = np.array([a in untried for a in A])
        running = A.index(self.running) if self.running else None
        oracle = self.params.policy == "largest_deficit"
        if oracle:  # a candidate's motivation is its own deficit
            M = np.where(cand, d, 0.0)
        explore = self.params.explore and rng is not None and not oracle
        choice = self.model.decide(
            M,
            cand,
            d,
            running=running,
            rng=rng if explore else None,
            untried=tried,
            perceived=perceived,
            explore=explore,
        )
        greedy = (
            choice
            if not explore
            else self.model.decide(M, cand, d, running=running, untried=tried, perceived=perceived, explore=False)
        )
        new = None if choice is None else A[choice]
        out = Outcome(
            action=new,
            previous=self.running,
            explored=choice != greedy,
            intensity=float(M[choice]) if choice is not None else 0.0,
        )
        if self.paused and new != self.paused and t - self.paused_at > self.params.resume_window:
            out.commands.append((self.paused, "stop"))
            self.paused = None
        if new != self.running:
            if self.running is not None:
                lost_stimulus = not perceived[running] and d[running] > 0
                if lost_stimulus and new is None:
                    out.commands.append((self.running, "pause"))
                    self.paused, self.paused_at = self.running, t
                elif d[running] > 0:
                    out.commands.append((self.running, "stop"))
                # else its deficit reached 0: the action is over and reports ``finished``
                # itself (a stop would hide that it was done)
            if new is not None:
                if new == self.paused:
                    out.commands.append((new, "resume"))
                    self.paused = None
                else:
                    if self.paused is not None:
                        out.commands.append((self.paused, "stop"))
                        self.paused = None
                    out.commands.append((new, "start"))
            self.running = new
        out.reason = self._reason(out, M, cand)
        if new is None:
            out.wants = self._wants(perceived, dict(zip(A, d)) if oracle else anticipation, d)
        return out

    def _wants(self, perceived: np.ndarray, anticipation: dict[str, float], d: np.ndarray) -> str | None:
        best, key = None, None
        for i, a in enumerate(self.actions):
            value = anticipation.get(a, 0.0)
            if perceived[i] or d[i] <= self.threshold or value < 0:
                continue
            if key is None or (value, d[i]) > key:
                best, key = a, (value, d[i])
        return best

    @staticmethod
    def _reason(out: Outcome, M: np.ndarray, cand: np.ndarray) -> str:
        if out.action is None:
            return "no candidate" if not cand.any() else "no motivation above 0"
        if out.action == out.previous:
            return "keeps the floor"
        return "explored" if out.explored else "highest motivation"
