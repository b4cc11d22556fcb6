"""Dynamic stimuli and rewards (paper §4.3, Fig. 5; docs/model.md §8 "timing").

Training: ``rounds`` rounds with the stimulus and the reward at random times (``draw``:
``coupled``, one deviate placing both at a fixed delay, or ``independent``); the learned
delay ``D̂`` is the channel's running mean of onset-to-reward delays. Then three test
rounds without learning: the reward ``early`` (before the expected time ``E = ST + D̂``),
``on_time`` (at ``E``) and ``late``, and an unexpected reward on untrained weights.

Output (metrics): per case the expected and reward times, the ``dip`` and ``burst`` of
δreg, and :func:`passes`: early and late need a dip and a burst beyond thresholds relative
to the unexpected burst, on time neither (the two exclude each other). The protocol in
full is in :func:`run`'s docstring.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from minibus.experiments.common import Result, held_deficits, process_index
from minibus.experiments.selection import PEAK_WINDOW
from minibus.model.config import ModelConfig
from minibus.model.dopamine import DopamineEngine, record_delays
from minibus.model.trials import run_trials

CASES = ("early", "on_time", "late")


class TimingParams(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    rounds: int = Field(100, ge=1)
    process: str = "feeding"
    deficit: float = Field(50.0, ge=0.0, le=100.0)
    duration: float = Field(500.0, gt=0.0)
    stimulus_mean: float = 100.0
    stimulus_std: float = Field(25.0, ge=0.0)
    stimulus_min: float = Field(50.0, ge=0.0)
    stimulus_max: float = 150.0
    reward_mean: float = 300.0
    reward_std: float = Field(25.0, ge=0.0)
    reward_min: float = 250.0
    reward_max: float = 350.0
    draw: Literal["coupled", "independent"] = "coupled"
    delay_jitter: float = Field(0.0, ge=0.0)  # s, std of a normal added to a coupled RT
    early_stimulus_time: float = Field(75.0, ge=0.0)
    early_advance: float = Field(80.0, ge=60.0)
    on_time_stimulus_time: float = Field(100.0, ge=0.0)
    late_stimulus_time: float = Field(60.0, ge=0.0)
    late_delay: float = Field(80.0, ge=60.0)
    dip_threshold: float = Field(0.05, gt=0.0)  # of the unexpected burst
    burst_ratio: float = Field(0.3, gt=0.0)  # of the unexpected burst


def passes(case: str, m: dict, params: TimingParams) -> bool:
    """Whether the measured ``m`` (``dip``, ``burst``, ``unexpected_burst``) shows the
    pattern expected of ``case`` (see :func:`run`)."""
    u = m["unexpected_burst"]
    dipped = m["dip"] < -params.dip_threshold * u
    surprised = m["burst"] > params.burst_ratio * u
    if case == "on_time":
        return (not dipped) and (not surprised)
    if case in ("early", "late"):
        return dipped and surprised
    raise ValueError(f"unknown case {case!r}")


def draw_times(params: TimingParams, rng: np.random.Generator) -> tuple[float, float]:
    """One training round's stimulus and reward times (``draw``, see :func:`run`)."""
    z = rng.normal()
    st = np.clip(params.stimulus_mean + params.stimulus_std * z, params.stimulus_min, params.stimulus_max)
    if params.draw == "independent":
        z = rng.normal()
    rt = params.reward_mean + params.reward_std * z
    if params.draw == "coupled" and params.delay_jitter > 0:
        rt += params.delay_jitter * rng.normal()
    return float(st), float(np.clip(rt, params.reward_min, params.reward_max))


def measure(t: np.ndarray, x: np.ndarray, expected: float, rt: float) -> dict[str, float]:
    at = (t >= rt) & (t < rt + PEAK_WINDOW)
    win = (t >= expected - 20.0) & (t < expected + PEAK_WINDOW) & ~at
    return {"dip": float(x[win].min()) if win.any() else 0.0, "burst": float(x[at].max())}


def run(config: ModelConfig, params: TimingParams, rng: np.random.Generator, progress=None) -> Result:
    """Runs the experiment.

    Training: ``rounds`` rounds with the stimulus time normal around ``stimulus_mean`` and the
    reward time normal around ``reward_mean``, each clipped to its range. How the two are
    drawn is ``draw``:

    * ``coupled`` (default): one normal deviate ``z`` per round places both,
      ``ST = stimulus_mean + stimulus_std·z`` and ``RT = reward_mean + reward_std·z`` (plus a
      normal ``delay_jitter``, 0 by default): the stimulus produces its reward a fixed delay
      later, at a random moment ("a stimulus produces a delayed reward at random moments",
      paper §4.3), and the robot learns when to expect it;
    * ``independent``: ``ST`` and ``RT`` drawn separately, so the delay spreads by
      ``sqrt(stimulus_std² + reward_std²)`` (35 s with the defaults).

    The *learned delay* ``D̂`` is the channel's running mean of onset-to-reward delays after
    training. Then three
    test rounds without learning, each with its stimulus at ``<case>_stimulus_time``:

    * ``early``: the reward ``early_advance`` s (at least 60) before the expected time
      ``E = ST + D̂``;
    * ``on_time``: the reward at ``E`` (the control);
    * ``late``: the reward ``late_delay`` s (at least 60) after ``E``;

    and an *unexpected* reward: the on-time round on untrained weights.

    Metrics per case: ``expected_time`` ``E``, ``reward_time``, ``dip`` (min δreg in
    ``[E − 20 s, E + 40 s)`` outside ``[RT, RT + 40 s)``, the reward's own window; 0 when
    that leaves nothing) and ``burst`` (max δreg in ``[RT, RT + 40 s)``); ``unexpected_burst``;
    ``passes`` per case (:func:`passes`, with ``dip_threshold`` and ``burst_ratio`` below).

    Pass conditions (:func:`passes`), with ``u`` the unexpected burst:

    * early and late (the paper's Fig. 5): ``dip < −dip_threshold·u`` and
      ``burst > burst_ratio·u``;
    * on time: ``dip ≥ −dip_threshold·u`` and ``burst ≤ burst_ratio·u``.

    The two sets exclude each other, so the on-time round fails either label.
    """
    from minibus.errors import ConfigError

    engine = DopamineEngine(config)
    prm = config.dopamine
    dt = prm.dt
    a = process_index(config, params.process)
    d = held_deficits(config, a, params.deficit)
    ch = engine.situation(d) * engine.A + a
    thr = config.homeostasis.activation_threshold
    red = min(config.processes[a].effect, params.deficit) if params.deficit > thr else 0.0
    rew = red * (1.0 + params.deficit / prm.vmax)
    if rew == 0:
        raise ConfigError("timing: the held deficit must be active (above the threshold)")
    steps = int(round(params.duration / dt))
    w_flat = engine.w.reshape(-1, engine.K)
    train_st, train_delay = [], []
    for r in range(1, params.rounds + 1):
        st, rt = draw_times(params, rng)
        st_i, rt_i = int(round(st / dt)), int(round(rt / dt))
        rt_i = min(max(rt_i, st_i + 1), steps - 1)
        train_st.append(st_i * dt)
        train_delay.append((rt_i - st_i) * dt)
        out = run_trials(
            w_flat[[ch]], [st_i], [rt_i], [rew], [rew], steps, prm, learn=True, tail=int(round(PEAK_WINDOW / dt))
        )
        w_flat[ch] = out.ws[0]
        record_delays(engine.delay_mean.reshape(-1), engine.delay_count.reshape(-1), np.array([ch]), out.delays)
        if progress is not None:
            progress.update(r)
    learned = float(engine.delay_mean.reshape(-1)[ch])
    offset = {"early": -params.early_advance, "on_time": 0.0, "late": params.late_delay}
    st_t = {
        "early": params.early_stimulus_time,
        "on_time": params.on_time_stimulus_time,
        "late": params.late_stimulus_time,
    }
    st_i = np.array([int(round(st_t[c] / dt)) for c in CASES])
    rt_i = np.array([int(round((st_t[c] + learned + offset[c]) / dt)) for c in CASES])
    if (rt_i <= st_i).any() or (rt_i * dt + PEAK_WINDOW > steps * dt).any():
        raise ConfigError(
            "timing: a test reward falls before its stimulus or after the "
            "round's end (check the *_stimulus_time, offsets and duration)"
        )
    ws = np.vstack([np.repeat(w_flat[[ch]], len(CASES), axis=0), np.zeros((1, engine.K))])
    st_all = np.append(st_i, st_i[1])
    rt_all = np.append(rt_i, rt_i[1])
    R = np.full(len(st_all), rew)
    out = run_trials(ws, st_all, rt_all, R, R, steps, prm, learn=False, record=True, beta=config.users.default_beta)
    t = out.t
    u_rt = rt_all[-1] * dt
    unexpected = measure(t, out.dreg[-1], u_rt, u_rt)["burst"]
    metrics: dict = {
        "learned_delay": learned,
        "unexpected_burst": unexpected,
        "training": {
            "draw": params.draw,
            "stimulus_mean": float(np.mean(train_st)),
            "stimulus_std": float(np.std(train_st)),
            "delay_std": float(np.std(train_delay)),
            "delay_min": float(min(train_delay)),
            "delay_max": float(max(train_delay)),
        },
    }
    curves = {}
    for j, name in enumerate(CASES):
        st, rt = st_i[j] * dt, rt_i[j] * dt
        expected = st + learned
        m = measure(t, out.dreg[j], expected, rt)
        m.update({"stimulus_time": float(st), "reward_time": float(rt), "expected_time": float(expected)})
        m["passes"] = passes(name, {**m, "unexpected_burst": unexpected}, params)
        metrics[name] = m
        curves[name] = {"t": t, "dreg": out.dreg[j], "v": out.v[j], "st": st, "rt": rt, "expected": expected}
    metrics["pass"] = all(metrics[name]["passes"] for name in CASES)
    return Result("timing", metrics, {"curves": curves}, engine)
