"""Autonomous action selection (paper §4.5, Fig. 7; docs/model.md §8 "selection").

Training (:func:`train`): every round gives every non-empty situation one trial, side by
side as one batch of :func:`minibus.model.trials.run_trials`, with random deficits inside
the situation, random available stimuli, an arbiter choice among the candidates and a
delayed reward (the chosen action's effect weighted by γ). Evaluation (:func:`evaluate`):
a frozen trial for every situation and action; an action's dopamine is its anticipatory
peak. Output (metrics): per situation the best action and whether it is *correct* (it
reduces an active deficit and none of larger effect is active). The protocol in full is in
:func:`run`'s docstring.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from minibus.experiments.common import Result
from minibus.model.arbiter import choose_batch
from minibus.model.config import ModelConfig
from minibus.model.dopamine import DopamineEngine, record_delays
from minibus.model.homeostasis import situation_mask
from minibus.model.trials import prepare_maps, run_trials

PEAK_WINDOW = 40.0  # s, the window of a stimulus or reward peak (docs/model.md §8)


class SelectionParams(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    rounds: int = Field(1000, ge=1)
    epsilon: float = Field(0.3, ge=0.0, le=1.0)
    stimulus_probability: float = Field(0.5, gt=0.0, le=1.0)
    delay_min: float = Field(180.0, gt=0.0)
    delay_max: float = Field(300.0, gt=0.0)
    tail: float = Field(20.0, ge=0.0)
    test_active_deficit: float = Field(60.0, ge=0.0, le=100.0)
    test_inactive_deficit: float = Field(10.0, ge=0.0, le=100.0)
    test_stimulus_time: float = Field(50.0, ge=0.0)
    test_delay: float = Field(240.0, gt=0.0)
    test_duration: float = Field(400.0, gt=0.0)


def situations_in_order(n: int) -> list[int]:
    """Non-empty situations, by number of active deficits then index (the paper's order)."""
    return sorted(range(1, 2**n), key=lambda s: (bin(s).count("1"), s))


def train(
    engine: DopamineEngine,
    params: SelectionParams,
    rng: np.random.Generator,
    rounds: int | None = None,
    progress=None,
) -> DopamineEngine:
    cfg = engine.config
    prm = cfg.dopamine
    n, A, K = engine.n, engine.A, engine.K
    dt = prm.dt
    thr = cfg.homeostasis.activation_threshold
    effect = np.array([p.effect for p in cfg.processes])
    arb = cfg.arbiter
    S = np.arange(1, 2**n)
    B = S.size
    masks = np.array([situation_mask(s, n) for s in S])
    w_flat = engine.w.reshape(-1, K)
    mean_flat = engine.delay_mean.reshape(-1)
    count_flat = engine.delay_count.reshape(-1)
    lo, hi = int(round(params.delay_min / dt)), int(round(params.delay_max / dt))
    tail = int(round(params.tail / dt))
    steps = max(hi, int(np.ceil(prm.horizon / dt - 1e-9))) + tail + 1
    rows = np.arange(B)
    rounds = params.rounds if rounds is None else rounds
    own = cfg.arbiter.candidates == "own_deficit"
    # every trial of a round has its onset at 0: one affine map per delay, computed at once
    prepare_maps(range(lo, hi + 1), steps, tail, K, prm)
    for r in range(rounds):
        d = np.where(masks, rng.uniform(thr, 100.0, (B, n)), rng.uniform(0.0, thr, (B, n)))
        d = np.where(masks, np.maximum(d, np.nextafter(thr, 101.0)), d)
        avail = rng.random((B, A)) < params.stimulus_probability
        fill = rng.integers(0, A, B)
        none = ~avail.any(axis=1)
        avail[rows[none], fill[none]] = True
        delay = rng.integers(lo, hi + 1, B)
        M = engine.w[S, :, 0] * prm.eta ** engine.delay_mean[S]
        untried = engine.delay_count[S] == 0
        cand = avail & (d > thr) if own else avail
        choice = choose_batch(M, cand, d, untried, rng, arb.exploration, params.epsilon, arb.temperature)
        lanes = np.flatnonzero(choice >= 0)
        if lanes.size:
            a = choice[lanes]
            ch = S[lanes] * A + a
            dd = d[lanes, a]
            red = np.where(dd > thr, np.minimum(effect[a], dd), 0.0)
            rew = red * (1.0 + dd / prm.vmax)
            out = run_trials(
                w_flat[ch],
                np.zeros(lanes.size, dtype=np.int64),
                delay[lanes],
                rew,
                rew,
                steps,
                prm,
                learn=True,
                tail=tail,
                closed_form=True,
            )
            w_flat[ch] = out.ws
            paid = rew != 0
            if paid.any():
                record_delays(mean_flat, count_flat, ch[paid], out.delays[paid])
        if progress is not None:
            progress.update(r + 1)
    return engine


def evaluate(engine: DopamineEngine, params: SelectionParams) -> tuple[dict, dict]:
    cfg = engine.config
    prm = cfg.dopamine
    n, A = engine.n, engine.A
    dt = prm.dt
    thr = cfg.homeostasis.activation_threshold
    effect = np.array([p.effect for p in cfg.processes])
    order = situations_in_order(n)
    lanes_S = np.repeat(order, A)
    lanes_a = np.tile(np.arange(A), len(order))
    masks = np.array([situation_mask(s, n) for s in lanes_S])
    d = np.where(masks, params.test_active_deficit, params.test_inactive_deficit)
    dd = d[np.arange(d.shape[0]), lanes_a]
    red = np.where(dd > thr, np.minimum(effect[lanes_a], dd), 0.0)
    rew = red * (1.0 + dd / prm.vmax)
    st = int(round(params.test_stimulus_time / dt))
    rt = st + int(round(params.test_delay / dt))
    steps = int(round(params.test_duration / dt))
    out = run_trials(
        engine.w[lanes_S, lanes_a],
        np.full(lanes_S.size, st),
        np.full(lanes_S.size, rt),
        rew,
        rew,
        steps,
        prm,
        learn=False,
        record=True,
        beta=cfg.users.default_beta,
    )
    win = (out.t >= st * dt) & (out.t < st * dt + PEAK_WINDOW)
    peaks = out.dreg[:, win].max(axis=1).reshape(len(order), A)
    situations = []
    curves = out.dreg.reshape(len(order), A, steps)
    for i, s in enumerate(order):
        active = situation_mask(s, n)
        best = int(np.argmax(peaks[i]))
        top_effect = effect[active].max()
        correct = bool(active[best] and peaks[i, best] > 0 and effect[best] >= top_effect)
        situations.append(
            {
                "deficits": [cfg.deficit_names[j] for j in np.flatnonzero(active)],
                "dopamine": {cfg.action_names[j]: float(peaks[i, j]) for j in range(A)},
                "best": cfg.action_names[best],
                "correct": correct,
            }
        )
    metrics = {
        "situations": situations,
        "correct": sum(s["correct"] for s in situations),
        "total": len(situations),
    }
    metrics["pass"] = bool(situations) and metrics["correct"] == metrics["total"]
    series = {"t": out.t, "curves": curves, "stimulus_time": st * dt, "reward_time": rt * dt}
    return metrics, series


def run(
    config: ModelConfig,
    params: SelectionParams,
    rng: np.random.Generator,
    progress=None,
    engine: DopamineEngine | None = None,
) -> Result:
    """Runs the experiment.

    Training protocol, per round, for every non-empty situation side by side (situations share
    no weights, so they form one batch of :func:`minibus.model.trials.run_trials`): random
    deficit levels inside the situation (active ones uniform in (threshold, 100], the others
    in [0, threshold)), each stimulus available with ``stimulus_probability`` (at least one),
    an arbiter choice among the candidates (:func:`minibus.model.arbiter.choose_batch` with
    the training ``epsilon``; with ``arbiter.candidates: own_deficit`` an available stimulus
    whose action's own deficit is active, with ``any_deficit`` any available stimulus), and the reward ``delay_min``..``delay_max`` seconds after
    the onset: one application of the chosen action's effect, ``Δd = min(effect, d)`` only
    for an active deficit, weighted by ``γ = 1 + d/vmax``.

    Evaluation: for every situation and action, a frozen trial (no learning) at the test
    deficit levels; the action's *dopamine* is its anticipatory peak, the maximum ``δreg``
    in ``[ST, ST + 40 s)``. A situation is *correct* when its best action reduces an active
    deficit and no active deficit belongs to an action of larger effect (so hunger/thirst win
    over fatigue/boredom, and fatigue over boredom).

    Public API::

        train(engine, params, rng, rounds=None, progress=None) -> engine   # in place
        evaluate(engine, params) -> (metrics, series)
        run(config, params, rng, progress=None, engine=None) -> Result
    """
    engine = engine if engine is not None else DopamineEngine(config)
    train(engine, params, rng, progress=progress)
    metrics, series = evaluate(engine, params)
    return Result("selection", metrics, series, engine)
