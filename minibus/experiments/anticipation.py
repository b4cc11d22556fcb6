"""Anticipation (paper §4.2, Fig. 4; docs/model.md §8 "anticipation").

Every round the trained action's stimulus appears at ``stimulus_time`` and stays until
the reward at ``reward_time``; the other deficits are inactive. Output (metrics): the
stimulus and reward dopamine peaks of the measured rounds, whether the expected reward
rises before the reward, the pace of learning (rounds 1, 30, 100, 150), and a sweep of
random (ST, RT) pairs, each trained alone, with the configured η and with η = 1; the
figure draws the shown rounds. The metrics in full are in :func:`run`'s docstring.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from minibus.experiments.common import Result, held_deficits, process_index
from minibus.experiments.selection import PEAK_WINDOW
from minibus.model.config import ModelConfig
from minibus.model.dopamine import DopamineEngine, record_delays
from minibus.model.trials import run_trials

PACE_ROUNDS = (1, 30, 70, 100, 150)


class AnticipationParams(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    rounds: int = Field(150, ge=1)
    stimulus_time: float = Field(70.0, ge=0.0)
    reward_time: float = Field(290.0, gt=0.0)
    duration: float = Field(400.0, gt=0.0)
    process: str = "feeding"
    deficit: float = Field(50.0, ge=0.0, le=100.0)
    shown_rounds: list[int] = [1, 30, 70, 100]
    sweep_pairs: int = Field(25, ge=0)
    sweep_rounds: int = Field(100, ge=1)
    sweep_stimulus_min: float = Field(40.0, ge=0.0)
    sweep_stimulus_max: float = Field(150.0, ge=0.0)
    sweep_delay_min: float = Field(150.0, gt=0.0)
    sweep_delay_max: float = Field(300.0, gt=0.0)
    reward_ratio_max: float = Field(0.3, gt=0.0)  # pass: reward peak <= this x round 1's


def peaks(t: np.ndarray, dreg: np.ndarray, st: float, rt: float) -> dict[str, float]:
    s = (t >= st) & (t < st + PEAK_WINDOW)
    r = (t >= rt) & (t < rt + PEAK_WINDOW)
    return {"stimulus_peak": float(dreg[s].max()), "reward_peak": float(dreg[r].max())}


def _reward(config: ModelConfig, a: int, deficit: float) -> tuple[float, float]:
    """(reward, pleasure input) of one application of action ``a`` at ``deficit``."""
    thr = config.homeostasis.activation_threshold
    red = min(config.processes[a].effect, deficit) if deficit > thr else 0.0
    rew = red * (1.0 + deficit / config.dopamine.vmax)
    return rew, rew


def sweep(config: ModelConfig, params: AnticipationParams, rng: np.random.Generator) -> dict:
    """Many (ST, RT) pairs side by side, each on its own weights (see :func:`run`)."""
    prm = config.dopamine
    dt = prm.dt
    B = params.sweep_pairs
    if B == 0:
        return {"pairs": [], "eta": {}}
    a = process_index(config, params.process)
    rew, pin = _reward(config, a, params.deficit)
    lo, hi = int(round(params.sweep_stimulus_min / dt)), int(round(params.sweep_stimulus_max / dt))
    dlo, dhi = int(round(params.sweep_delay_min / dt)), int(round(params.sweep_delay_max / dt))
    st = rng.integers(lo, hi + 1, B)
    rt = st + rng.integers(dlo, dhi + 1, B)
    steps = int(rt.max() + round(PEAK_WINDOW / dt) + 1)
    ws = np.zeros((B, prm.n_micro))
    R = np.full(B, rew)
    beta = config.users.default_beta
    etas = {str(prm.eta): prm, "1.0": prm.model_copy(update={"eta": 1.0})}
    measured: dict[str, dict[int, np.ndarray]] = {k: {} for k in etas}
    last = params.sweep_rounds
    for r in range(1, last + 1):
        if r in (1, last):  # record this round's curves (before its learning is applied)
            for name, p in etas.items():
                out = run_trials(ws, st, rt, R, np.full(B, pin), steps, p, learn=True, record=True, beta=beta)
                t = out.t
                pk = np.array(
                    [
                        [peaks(t, out.dreg[b], st[b] * dt, rt[b] * dt)[f] for f in ("stimulus_peak", "reward_peak")]
                        for b in range(B)
                    ]
                )
                measured[name][r] = pk
            ws = out.ws
        else:
            ws = run_trials(
                ws, st, rt, R, np.full(B, pin), steps, prm, learn=True, tail=int(round(PEAK_WINDOW / dt))
            ).ws
    res: dict = {"pairs": [[float(s * dt), float(x * dt)] for s, x in zip(st, rt)], "rounds": last, "eta": {}}
    for name in etas:
        first, end = measured[name][1], measured[name][last]
        ratio = end[:, 1] / np.maximum(first[:, 1], 1e-12)
        margin = end[:, 0] - end[:, 1]
        ok = (ratio <= params.reward_ratio_max) & (margin > 0)
        res["eta"][name] = {
            "reward_ratio": [float(x) for x in ratio],
            "worst_reward_ratio": float(ratio.max()),
            "min_stimulus_minus_reward": float(margin.min()),
            "passing": int(ok.sum()),
            "total": B,
        }
    return res


def conditions(m: dict) -> dict[str, bool]:
    """The pass conditions (docs/model.md §8) of the metrics ``m``, by name; a condition
    whose rounds were not run is not listed."""
    r = m["rounds"]
    out: dict[str, bool] = {}
    if "1" in r:
        out["round_1_reward_first"] = bool(
            r["1"]["reward_peak"] > 1.0 and r["1"]["reward_peak"] > 10 * max(r["1"]["stimulus_peak"], 0.01)
        )
    if "100" in r:
        out["round_100_stimulus_first"] = bool(
            r["100"]["stimulus_peak"] > r["100"]["reward_peak"] > 0 and r["100"]["stimulus_peak"] > 2.0
        )
    out["expected_reward_rises"] = bool(m["expected_reward_rises"])
    pace = m.get("pace") or {}
    if pace:
        out["pace"] = bool(
            pace["stimulus_30_over_100"] >= 0.25
            and pace["reward_30_over_1"] < 1.0
            and pace["change_100_150"] <= 0.10
            and pace["overshoot"] <= 0.10
        )
    for eta, e in (m.get("sweep") or {}).get("eta", {}).items():
        out[f"sweep_eta_{eta}"] = bool(e["passing"] == e["total"])
    return out


def run(config: ModelConfig, params: AnticipationParams, rng: np.random.Generator, progress=None) -> Result:
    """Runs the experiment.

    Every round the stimulus of the trained process's action appears at ``stimulus_time`` and
    stays until the reward at ``reward_time`` (one application of the action's effect on the
    held deficit, weighted by γ); the other deficits are inactive. Rounds ``shown_rounds``
    are drawn (learning stays on during them); the rounds of the pace conditions (1, 30,
    70, 100, 150, as far as ``rounds`` goes) are measured too.

    Metrics:

    * ``rounds``: for each measured round, ``stimulus_peak`` (max δreg in [ST, ST+40 s)) and
      ``reward_peak`` (max δreg in [RT, RT+40 s));
    * ``expected_reward_rises``: in round 100 (or the last measured round) ``v`` just before
      the reward is positive and above ``v`` at ST;
    * ``pace``: ``stimulus_30_over_100`` (round 30's stimulus peak over round 100's),
      ``reward_30_over_1``, ``change_100_150`` (|stimulus peak 100 − 150| / peak 150) and
      ``overshoot`` (largest learned weight over the reward, minus 1);
    * ``sweep``: ``sweep_pairs`` (ST, RT) pairs drawn from the seed (ST in [sweep_stimulus_min,
      sweep_stimulus_max], RT − ST in [sweep_delay_min, sweep_delay_max], whole seconds), each
      trained alone for ``sweep_rounds`` rounds; per η (the configured one and 1) each pair's
      round-``sweep_rounds`` reward peak over round 1's (``reward_ratio``), the worst of them,
      the smallest stimulus − reward peak difference, and how many pairs pass both conditions.
    """
    from minibus.errors import ConfigError

    if not params.stimulus_time < params.reward_time < params.duration:
        raise ConfigError("anticipation: need stimulus_time < reward_time < duration")
    if params.sweep_stimulus_min > params.sweep_stimulus_max or params.sweep_delay_min > params.sweep_delay_max:
        raise ConfigError("anticipation: sweep ranges need min <= max")
    engine = DopamineEngine(config)
    prm = config.dopamine
    dt = prm.dt
    a = process_index(config, params.process)
    d = held_deficits(config, a, params.deficit)
    S = engine.situation(d)
    ch = S * engine.A + a
    rew, pin = _reward(config, a, params.deficit)
    st, rt = int(round(params.stimulus_time / dt)), int(round(params.reward_time / dt))
    steps = int(round(params.duration / dt))
    w_flat = engine.w.reshape(-1, engine.K)
    shown = sorted(set(params.shown_rounds))
    measured = sorted(set(shown) | set(PACE_ROUNDS))
    rounds: dict[str, dict] = {}
    curves: dict[int, dict] = {}
    for r in range(1, params.rounds + 1):
        rec = r in measured
        out = run_trials(
            w_flat[[ch]],
            [st],
            [rt],
            [rew],
            [pin],
            steps,
            prm,
            learn=True,
            record=rec,
            beta=config.users.default_beta,
            tail=int(round(PEAK_WINDOW / dt)),
        )
        w_flat[ch] = out.ws[0]
        if rew != 0:
            record_delays(engine.delay_mean.reshape(-1), engine.delay_count.reshape(-1), np.array([ch]), out.delays)
        if rec:
            rounds[str(r)] = peaks(out.t, out.dreg[0], st * dt, rt * dt)
            if r in shown:
                curves[r] = {"t": out.t, "dreg": out.dreg[0], "v": out.v[0]}
        if progress is not None:
            progress.update(r)
    last = 100 if 100 in curves else (max(curves) if curves else None)
    rises = False
    if last is not None:
        v = curves[last]["v"]
        rises = bool(v[rt - 1] > 0 and v[rt - 1] > v[st])
    pace = {}
    if all(str(r) in rounds for r in (1, 30, 100, 150)):
        s = {r: rounds[str(r)]["stimulus_peak"] for r in (30, 100, 150)}
        pace = {
            "stimulus_30_over_100": s[30] / s[100] if s[100] else 0.0,
            "reward_30_over_1": rounds["30"]["reward_peak"] / rounds["1"]["reward_peak"]
            if rounds["1"]["reward_peak"]
            else float("inf"),
            "change_100_150": abs(s[100] - s[150]) / abs(s[150]) if s[150] else float("inf"),
            "overshoot": float(w_flat[ch].max() / rew - 1.0) if rew else 0.0,
        }
    metrics = {
        "rounds": {k: rounds[k] for k in sorted(rounds, key=int)},
        "expected_reward_rises": rises,
        "pace": pace,
        "sweep": sweep(config, params, rng),
        "stimulus_time": st * dt,
        "reward_time": rt * dt,
    }
    metrics["conditions"] = conditions(metrics)
    metrics["pass"] = all(metrics["conditions"].values())
    return Result("anticipation", metrics, {"curves": curves, "st": st * dt, "rt": rt * dt}, engine)
