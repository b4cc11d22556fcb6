"""Adaptation: an action that stops paying is abandoned, and taken up again (docs/model.md).

The tested process's channel and those of ``others`` are trained side by side with their
deficits held active; then, every round, all their stimuli appear together and the
arbiter chooses (the paper's candidate rule, online exploration); only the chosen
action's channel runs its trial and learns. ``extinction``: the tested action's effect is
``extinct_effect`` (0: broccoli that no longer feeds); ``recovery``: its effect is back.

Output (metrics): per phase ``rounds_to_motivation``, ``rounds_to_choice`` and the choice
counts, and ``preferred_before``; ``null`` when it did not happen within the phase. Pass:
preferred before, and both counts found in both phases; with ``learning: false`` it
fails. An inconsistent protocol is a :class:`minibus.errors.ConfigError`. The protocol in
full is in :func:`run`'s docstring.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from minibus.errors import ConfigError
from minibus.experiments.common import Result, process_index
from minibus.experiments.selection import PEAK_WINDOW
from minibus.model.arbiter import Arbiter, candidates
from minibus.model.config import ModelConfig
from minibus.model.dopamine import DopamineEngine, record_delays
from minibus.model.trials import run_trials


class AdaptationParams(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    process: str = "feeding"
    others: list[str] = ["entertainment"]
    deficit: float = Field(50.0, ge=0.0, le=100.0)
    train_rounds: int = Field(150, ge=0)
    extinction_rounds: int = Field(150, ge=1)
    recovery_rounds: int = Field(200, ge=1)
    stimulus_time: float = Field(70.0, ge=0.0)
    reward_time: float = Field(290.0, gt=0.0)
    duration: float = Field(400.0, gt=0.0)
    extinct_effect: float = Field(0.0, ge=0.0)
    learning: bool = True
    recovery_stimuli: Literal["alone", "all"] = "alone"
    streak: int = Field(3, ge=1)
    shown_rounds: list[int] = [1, 10, 30, 100]


class _Trials:
    """Single-channel trials at the protocol's fixed times (the engine's knowledge)."""

    def __init__(self, engine: DopamineEngine, d: np.ndarray, params: AdaptationParams):
        self.engine = engine
        cfg = engine.config
        self.prm = cfg.dopamine
        dt = self.prm.dt
        self.d = d
        self.thr = cfg.homeostasis.activation_threshold
        self.st = int(round(params.stimulus_time / dt))
        self.rt = int(round(params.reward_time / dt))
        self.steps = int(round(params.duration / dt))
        self.tail = int(round(PEAK_WINDOW / dt))
        self.S = engine.situation(d)

    def reward(self, a: int, effect: float) -> float:
        red = min(effect, self.d[a]) if self.d[a] > self.thr else 0.0
        return red * (1.0 + self.d[a] / self.prm.vmax)

    def run(self, actions: list[int], rewards: list[float], record: bool = False):
        eng = self.engine
        ch = np.array([self.S * eng.A + a for a in actions])
        w_flat = eng.w.reshape(-1, eng.K)
        B = len(actions)
        rew = np.asarray(rewards, dtype=float)
        if not (eng.learning or record):
            return None  # frozen: a trial changes nothing
        out = run_trials(
            w_flat[ch],
            np.full(B, self.st),
            np.full(B, self.rt),
            rew,
            rew,
            self.steps,
            self.prm,
            learn=eng.learning,
            record=record,
            beta=eng.config.users.default_beta,
            tail=self.tail,
            closed_form=eng.learning and not record,
        )
        if eng.learning:
            w_flat[ch] = out.ws
            paid = rew != 0
            if paid.any():
                record_delays(eng.delay_mean.reshape(-1), eng.delay_count.reshape(-1), ch[paid], out.delays[paid])
        return out


def resolve(config: ModelConfig, name: str) -> int:
    """Index of the process named ``name``, or of the process whose action it is."""
    if name in config.action_names and name not in config.process_names:
        return config.action_names.index(name)
    if name in config.process_names:
        return process_index(config, name)
    raise ConfigError(
        f"unknown process or action {name!r} (processes: "
        f"{', '.join(config.process_names)}; actions: "
        f"{', '.join(config.action_names)})"
    )


def _first_streak(flags: list[bool], streak: int) -> int | None:
    run = 0
    for i, f in enumerate(flags):
        run = run + 1 if f else 0
        if run >= streak:
            return i - streak + 2  # 1-based round where the streak started
    return None


def run(config: ModelConfig, params: AdaptationParams, rng: np.random.Generator, progress=None) -> Result:
    """Runs the experiment.

    The paper claims "adaptation, learning, and anticipation"; this measures adaptation.

    Protocol. The deficits of ``process`` (the tested action's; a process or an action name,
    ``feeding`` or ``eat``) and of every process (or action) in ``others`` are held at ``deficit`` (active), the rest inactive. Their channels are first
    trained side by side for ``train_rounds`` rounds (stimulus at ``stimulus_time``, reward,
    one application of the action's effect weighted by γ, at ``reward_time``). Then, every
    round, all their stimuli appear together at ``stimulus_time``; the arbiter chooses among
    the candidates (stimulus perceived and the action's own deficit active, the paper's rule,
    ``minibus.experiments.common.candidates``) from the engine's motivations, with the online exploration of
    ``config.arbiter``; only the chosen action's channel runs its trial and learns (as in
    the selection protocol). Two phases:

    ``extinction``  ``extinction_rounds`` rounds in which the tested action's effect is
                    ``extinct_effect`` (0: broccoli that no longer feeds), every stimulus shown;
    ``recovery``    ``recovery_rounds`` rounds with its effect back and its stimulus shown
                    alone (``recovery_stimuli: alone``, the default). With ``all`` the
                    alternatives are shown too, and a robot that has learned to avoid the
                    action takes it only when it explores (docs/model.md).

    Metrics per phase: ``rounds_to_motivation`` (the first round at whose end the tested
    action's motivation is below the best alternative's, in extinction, or above it again,
    in recovery); ``rounds_to_choice``, in extinction the first round of ``streak``
    consecutive rounds in which the robot chose an alternative, in recovery the first round
    of ``streak`` consecutive rounds after which the robot, shown every stimulus, would
    choose the tested action again (a greedy probe that does not learn); the choice counts;
    ``preferred_before`` (the tested action had the highest motivation after training).
    ``null`` when it did not happen within the phase; a recovery count is ``null`` too when
    extinction never took that away (a motivation that never fell is not "above again"). Pass: preferred before, and both counts
    found in both phases. With ``learning: false`` (or
    ``extinct_effect`` equal to the effect) nothing changes and the experiment fails.
    """
    if not params.stimulus_time < params.reward_time < params.duration:
        raise ConfigError("adaptation: need stimulus_time < reward_time < duration")
    a = resolve(config, params.process)
    others = [resolve(config, o) for o in params.others]
    if not others or a in others:
        raise ConfigError("adaptation: others must name at least one process other than process")
    group = [a, *others]
    d = np.zeros(config.n)
    d[group] = params.deficit
    effect = np.array([p.effect for p in config.processes])
    engine = DopamineEngine(config)
    trials = _Trials(engine, d, params)
    done = 0
    for _ in range(params.train_rounds):
        trials.run(group, [trials.reward(g, effect[g]) for g in group])
        done += 1
        if progress is not None:
            progress.update(done)
    engine.learning = params.learning
    perceived = np.zeros(config.n, dtype=bool)
    perceived[group] = True
    cand = candidates(config, d, perceived)
    solo = np.zeros(config.n, dtype=bool)
    solo[a] = True
    arbiter = Arbiter(config.arbiter)

    def motivation() -> np.ndarray:
        return engine.motivation(d, perceived)[0]

    M0 = motivation()
    preferred = bool(M0[a] > max(M0[o] for o in others))
    phases = {
        "extinction": (params.extinction_rounds, params.extinct_effect),
        "recovery": (params.recovery_rounds, float(effect[a])),
    }
    shown = set(params.shown_rounds)
    motivation_log = [M0.tolist()]
    choices_log: list[int] = []
    metrics: dict = {
        "action": config.action_names[a],
        "alternatives": [config.action_names[o] for o in others],
        "motivation_before": {config.action_names[g]: float(M0[g]) for g in group},
        "preferred_before": preferred,
    }
    curves: dict = {}
    for phase, (rounds, eff) in phases.items():
        below, left = [], []
        counts = {config.action_names[g]: 0 for g in group}
        counts["idle"] = 0
        for r in range(1, rounds + 1):
            # extinction: every stimulus shown; recovery: the tested one alone (or all)
            seen = perceived if (phase == "extinction" or params.recovery_stimuli == "all") else solo
            M, _, untried = engine.motivation(d, seen)
            choice = arbiter.decide(M, candidates(config, d, seen), d, None, rng, untried, seen)
            record = phase == "extinction" and r in shown
            if choice is not None:
                paid = trials.reward(choice, eff if choice == a else effect[choice])
                out = trials.run([choice], [paid], record=record)
                if record and choice == a:
                    curves[r] = {"t": out.t, "dreg": out.dreg[0], "v": out.v[0]}
            counts["idle" if choice is None else config.action_names[choice]] += 1
            Mr = motivation()
            motivation_log.append(Mr.tolist())
            choices_log.append(-1 if choice is None else choice)
            best_other = max(Mr[o] for o in others)
            below.append(bool(Mr[a] < best_other) if phase == "extinction" else bool(Mr[a] > best_other))
            if phase == "extinction":
                left.append(choice != a)
            else:  # would it take it again, everything shown? (greedy probe, no learning)
                Mp, _, up = engine.motivation(d, perceived)
                left.append(arbiter.decide(Mp, cand, d, None, None, up, perceived, explore=False) == a)
            done += 1
            if progress is not None:
                progress.update(done)
        to_motivation = next((i + 1 for i, b in enumerate(below) if b), None)
        to_choice = _first_streak(left, params.streak)
        if phase == "recovery":  # "above again", "chosen again": only what extinction took away
            lost = metrics["extinction"]
            to_motivation = to_motivation if lost["rounds_to_motivation"] is not None else None
            to_choice = to_choice if lost["rounds_to_choice"] is not None else None
        metrics[phase] = {
            "rounds": rounds,
            "effect": eff,
            "rounds_to_motivation": to_motivation,
            "rounds_to_choice": to_choice,
            "choices": counts,
            "motivation_end": {config.action_names[g]: float(motivation_log[-1][g]) for g in group},
        }
    metrics["pass"] = bool(
        preferred
        and all(
            metrics[p]["rounds_to_motivation"] is not None and metrics[p]["rounds_to_choice"] is not None
            for p in phases
        )
    )
    series = {
        "motivation": np.array(motivation_log),
        "choices": np.array(choices_log),
        "group": group,
        "names": config.action_names,
        "curves": curves,
        "extinction_rounds": params.extinction_rounds,
        "st": trials.st * config.dopamine.dt,
        "rt": trials.rt * config.dopamine.dt,
    }
    return Result("adaptation", metrics, series, engine)
