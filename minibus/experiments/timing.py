"""Dynamic stimuli and rewards (paper §4.3, Fig. 5; MODEL.md §8 "timing").

Training: ``rounds`` rounds with the stimulus time normal around ``stimulus_mean`` and the
reward time normal around ``reward_mean``, each clipped to its range. Then two test
rounds without learning: an *early* reward and a *late* one.

Metrics: ``early.reward_peak`` (max δreg in [RT, RT+40 s)) and ``early.min_after_reward``
(min δreg in (RT, RT+40 s]); ``late.min_before_reward`` (min δreg in [ST+40 s, RT)) and
``late.reward_peak``.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from minibus.experiments.common import Result, held_deficits, process_index
from minibus.experiments.selection import PEAK_WINDOW
from minibus.model.config import ModelConfig
from minibus.model.dopamine import DopamineEngine, record_delays
from minibus.model.trials import run_trials


class TimingParams(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    rounds: int = Field(100, ge=1)
    process: str = "feeding"
    deficit: float = Field(50.0, ge=0.0, le=100.0)
    duration: float = Field(450.0, gt=0.0)
    stimulus_mean: float = 100.0
    stimulus_std: float = Field(25.0, ge=0.0)
    stimulus_min: float = Field(50.0, ge=0.0)
    stimulus_max: float = 150.0
    reward_mean: float = 300.0
    reward_std: float = Field(25.0, ge=0.0)
    reward_min: float = 250.0
    reward_max: float = 350.0
    early_stimulus_time: float = 75.0
    early_reward_time: float = 280.0
    late_stimulus_time: float = 60.0
    late_reward_time: float = 350.0


def run(config: ModelConfig, params: TimingParams, rng: np.random.Generator,
        progress=None) -> Result:
    engine = DopamineEngine(config)
    prm = config.dopamine
    dt = prm.dt
    a = process_index(config, params.process)
    d = held_deficits(config, a, params.deficit)
    ch = engine.situation(d) * engine.A + a
    thr = config.homeostasis.activation_threshold
    red = min(config.processes[a].effect, params.deficit) if params.deficit > thr else 0.0
    rew = red * (1.0 + params.deficit / prm.vmax)
    steps = int(round(params.duration / dt))
    w_flat = engine.w.reshape(-1, engine.K)
    for r in range(1, params.rounds + 1):
        st = np.clip(rng.normal(params.stimulus_mean, params.stimulus_std),
                     params.stimulus_min, params.stimulus_max)
        rt = np.clip(rng.normal(params.reward_mean, params.reward_std),
                     params.reward_min, params.reward_max)
        st_i, rt_i = int(round(st / dt)), int(round(rt / dt))
        rt_i = min(max(rt_i, st_i + 1), steps - 1)
        out = run_trials(w_flat[[ch]], [st_i], [rt_i], [rew], [rew], steps, prm,
                         learn=True, tail=int(round(PEAK_WINDOW / dt)))
        w_flat[ch] = out.ws[0]
        if rew != 0:
            record_delays(engine.delay_mean.reshape(-1), engine.delay_count.reshape(-1),
                          np.array([ch]), out.delays)
        if progress is not None:
            progress.update(r)
    tests = {"early": (params.early_stimulus_time, params.early_reward_time),
             "late": (params.late_stimulus_time, params.late_reward_time)}
    st_i = np.array([int(round(v[0] / dt)) for v in tests.values()])
    rt_i = np.array([int(round(v[1] / dt)) for v in tests.values()])
    out = run_trials(np.repeat(w_flat[[ch]], 2, axis=0), st_i, rt_i, [rew, rew], [rew, rew],
                     steps, prm, learn=False, record=True, beta=config.users.default_beta)
    t = out.t
    metrics: dict[str, dict] = {}
    curves = {}
    for j, name in enumerate(tests):
        st, rt = st_i[j] * dt, rt_i[j] * dt
        x = out.dreg[j]
        at = (t >= rt) & (t < rt + PEAK_WINDOW)
        after = (t > rt) & (t <= rt + PEAK_WINDOW)
        before = (t >= st + PEAK_WINDOW) & (t < rt)
        if name == "early":
            metrics[name] = {"reward_peak": float(x[at].max()),
                             "min_after_reward": float(x[after].min())}
        else:
            metrics[name] = {"min_before_reward": float(x[before].min()),
                             "reward_peak": float(x[at].max())}
        metrics[name].update({"stimulus_time": float(st), "reward_time": float(rt)})
        curves[name] = {"t": t, "dreg": x, "v": out.v[j], "st": st, "rt": rt}
    return Result("timing", metrics, {"curves": curves}, engine)
