"""Learning to avoid negative situations (paper §4.4, Fig. 6; docs/model.md §8 "users").

Two robots, each trained ``rounds`` rounds with one user: the user appears (stimulus of the
trained process, "user" by default) at a uniform time in [stimulus_min, stimulus_max] and
the interaction's reward comes at a uniform time in [reward_min, reward_max]: a caress of
random positive intensity (friendly) or a hit of random negative intensity (unfriendly),
an external reward with no deficit reduction (so no pleasure).

Metrics per user: ``onset_dopamine`` (the δreg of largest magnitude in [ST, ST+40 s) of
the last round) and ``engages`` (whether the trained arbiter, seeing the user with the
deficit active, chooses to play).
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from minibus.experiments.common import Result, held_deficits, process_index
from minibus.experiments.selection import PEAK_WINDOW
from minibus.model.arbiter import Arbiter
from minibus.model.config import ModelConfig
from minibus.model.dopamine import DopamineEngine, record_delays
from minibus.model.trials import run_trials


class UserAdaptationParams(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    rounds: int = Field(100, ge=1)
    process: str = "entertainment"
    deficit: float = Field(50.0, ge=0.0, le=100.0)
    duration: float = Field(450.0, gt=0.0)
    stimulus_min: float = Field(50.0, ge=0.0)
    stimulus_max: float = 150.0
    reward_min: float = 250.0
    reward_max: float = 350.0
    caress_min: float = Field(2.0, ge=0.0)
    caress_max: float = Field(6.0, ge=0.0)
    hit_min: float = Field(2.0, ge=0.0)
    hit_max: float = Field(6.0, ge=0.0)


def conditions(m: dict) -> dict[str, bool]:
    """The pass conditions (docs/model.md §8): a friendly user's onset dopamine is
    positive and the arbiter engages, an unfriendly one's negative and it declines."""
    f, u = m["friendly"], m["unfriendly"]
    return {
        "friendly_played": bool(f["onset_dopamine"] > 0 and f["engages"]),
        "unfriendly_declined": bool(u["onset_dopamine"] < 0 and not u["engages"]),
    }


def run(config: ModelConfig, params: UserAdaptationParams, rng: np.random.Generator, progress=None) -> Result:
    prm = config.dopamine
    dt = prm.dt
    a = process_index(config, params.process)
    d = held_deficits(config, a, params.deficit)
    steps = int(round(params.duration / dt))
    metrics: dict = {}
    curves: dict[str, dict] = {}
    engines = {}
    done = 0
    for name, sign, lo, hi in (
        ("friendly", 1.0, params.caress_min, params.caress_max),
        ("unfriendly", -1.0, params.hit_min, params.hit_max),
    ):
        engine = DopamineEngine(config)
        ch = engine.situation(d) * engine.A + a
        w_flat = engine.w.reshape(-1, engine.K)
        for r in range(1, params.rounds + 1):
            st_i = int(round(rng.uniform(params.stimulus_min, params.stimulus_max) / dt))
            rt_i = int(round(rng.uniform(params.reward_min, params.reward_max) / dt))
            rt_i = min(max(rt_i, st_i + 1), steps - 1)
            rew = sign * rng.uniform(lo, hi)
            last = r == params.rounds
            out = run_trials(
                w_flat[[ch]],
                [st_i],
                [rt_i],
                [rew],
                [0.0],
                steps,
                prm,
                learn=True,
                record=last,
                beta=config.users.default_beta,
                tail=int(round(PEAK_WINDOW / dt)),
            )
            w_flat[ch] = out.ws[0]
            if rew != 0:
                record_delays(engine.delay_mean.reshape(-1), engine.delay_count.reshape(-1), np.array([ch]), out.delays)
            done += 1
            if progress is not None:
                progress.update(done)
        x, t = out.dreg[0], out.t
        win = (t >= st_i * dt) & (t < st_i * dt + PEAK_WINDOW)
        seg = x[win]
        onset = float(seg[np.argmax(np.abs(seg))])
        perceived = np.zeros(engine.A, dtype=bool)
        perceived[a] = True
        M, cand, untried = engine.motivation(d, perceived)
        choice = Arbiter(config.arbiter).decide(M, cand, d, None, rng, untried, perceived)
        metrics[name] = {"onset_dopamine": onset, "engages": choice == a, "motivation": float(M[a])}
        curves[name] = {"t": t, "dreg": x, "v": out.v[0], "st": st_i * dt, "rt": rt_i * dt}
        engines[name] = engine
    metrics["conditions"] = conditions(metrics)
    metrics["pass"] = all(metrics["conditions"].values())
    return Result("users", metrics, {"curves": curves, "engines": engines})
