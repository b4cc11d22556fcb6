"""Anticipation (paper §4.2, Fig. 4; MODEL.md §8 "anticipation").

Every round the stimulus of the trained process's action appears at ``stimulus_time`` and
stays until the reward at ``reward_time`` (one application of the action's effect on the
held deficit, weighted by γ); the other deficits are inactive. Rounds ``shown_rounds``
are recorded (learning stays on during them).

Metrics: for each shown round, ``stimulus_peak`` (max δreg in [ST, ST+40 s)) and
``reward_peak`` (max δreg in [RT, RT+40 s)); ``expected_reward_rises``: in round 100 (or
the last shown round) ``v`` just before the reward is positive and above ``v`` at ST.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from minibus.experiments.common import Result, held_deficits, process_index
from minibus.experiments.selection import PEAK_WINDOW
from minibus.model.config import ModelConfig
from minibus.model.dopamine import DopamineEngine, record_delays
from minibus.model.trials import run_trials


class AnticipationParams(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    rounds: int = Field(150, ge=1)
    stimulus_time: float = Field(70.0, ge=0.0)
    reward_time: float = Field(290.0, gt=0.0)
    duration: float = Field(400.0, gt=0.0)
    process: str = "feeding"
    deficit: float = Field(50.0, ge=0.0, le=100.0)
    shown_rounds: list[int] = [1, 30, 70, 100]


def peaks(t: np.ndarray, dreg: np.ndarray, st: float, rt: float) -> dict[str, float]:
    s = (t >= st) & (t < st + PEAK_WINDOW)
    r = (t >= rt) & (t < rt + PEAK_WINDOW)
    return {"stimulus_peak": float(dreg[s].max()), "reward_peak": float(dreg[r].max())}


def run(config: ModelConfig, params: AnticipationParams, rng: np.random.Generator,
        progress=None) -> Result:
    from minibus.errors import ConfigError

    if not params.stimulus_time < params.reward_time < params.duration:
        raise ConfigError("anticipation: need stimulus_time < reward_time < duration")
    engine = DopamineEngine(config)
    prm = config.dopamine
    dt = prm.dt
    a = process_index(config, params.process)
    d = held_deficits(config, a, params.deficit)
    S = engine.situation(d)
    ch = S * engine.A + a
    thr = config.homeostasis.activation_threshold
    red = min(config.processes[a].effect, params.deficit) if params.deficit > thr else 0.0
    rew = red * (1.0 + params.deficit / prm.vmax)
    st, rt = int(round(params.stimulus_time / dt)), int(round(params.reward_time / dt))
    steps = int(round(params.duration / dt))
    w_flat = engine.w.reshape(-1, engine.K)
    shown = sorted(set(params.shown_rounds))
    rounds: dict[str, dict] = {}
    curves: dict[int, dict] = {}
    for r in range(1, params.rounds + 1):
        rec = r in shown
        out = run_trials(w_flat[[ch]], [st], [rt], [rew], [red * (1.0 + params.deficit / prm.vmax)],
                         steps, prm, learn=True, record=rec, beta=config.users.default_beta,
                         tail=int(round(PEAK_WINDOW / dt)))
        w_flat[ch] = out.ws[0]
        if rew != 0:
            record_delays(engine.delay_mean.reshape(-1), engine.delay_count.reshape(-1),
                          np.array([ch]), out.delays)
        if rec:
            rounds[str(r)] = peaks(out.t, out.dreg[0], st * dt, rt * dt)
            curves[r] = {"t": out.t, "dreg": out.dreg[0], "v": out.v[0]}
        if progress is not None:
            progress.update(r)
    last = 100 if 100 in curves else (max(curves) if curves else None)
    rises = False
    if last is not None:
        v = curves[last]["v"]
        rises = bool(v[rt - 1] > 0 and v[rt - 1] > v[st])
    metrics = {"rounds": rounds, "expected_reward_rises": rises,
               "stimulus_time": st * dt, "reward_time": rt * dt}
    return Result("anticipation", metrics, {"curves": curves, "st": st * dt, "rt": rt * dt},
                  engine)
