"""Bulk trials: many independent single-trace trials stepped side by side.

The experiments' protocols are made of trials in which one channel sees one stimulus
onset at ``ST`` and one reward at ``RT``. Channels share no weights, so ``B`` trials of
``B`` distinct channels advance together as one batch of ``(B,)`` and ``(B, K)`` arrays
(:func:`run_trials`), with the equations and order of
:class:`minibus.model.dopamine.DopamineEngine` (a test checks both give the same
numbers), or in closed form (one cached affine map per feature sequence, docs/model.md).
Quantities that do not feed back into learning (``v``, pleasure, ``Δ``, ``δreg``) are
computed after the loop from the recorded ``V`` and ``δvr``, and only when asked.
Output: the weights after the trials, the delays and, with ``record``, the traces; the
API is listed in :func:`run_trials`'s docstring.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from minibus.model.config import DopamineParams


@dataclass
class TrialsOutput:
    ws: np.ndarray
    delays: np.ndarray
    t: np.ndarray | None = None
    dreg: np.ndarray | None = None
    v: np.ndarray | None = None
    V: np.ndarray | None = None
    dvr: np.ndarray | None = None
    p: np.ndarray | None = None


#: the affine map of each trial ``(n, rt, paid)`` under the parameters of :func:`_params_key`
_MAPS: dict[tuple[tuple[int, int, bool], tuple[object, ...]], np.ndarray] = {}
_MAPS_SIZE = 4096  # affine maps kept (one per relative feature sequence; ~8 KB each)


def _params_key(K: int, params: DopamineParams) -> tuple[object, ...]:
    return (
        K,
        params.lam_step,
        params.trace_gain,
        params.alpha_v,
        params.dt,
        params.tau_delta,
        params.micro_t,
        params.horizon,
        params.trace_end,
        params.reward_closes_microstate,
        params.closed_microstate_trace,
    )


def features(
    ti: np.ndarray, onset: np.ndarray, rstep: np.ndarray, paid: np.ndarray, K: int, params: DopamineParams
) -> tuple[np.ndarray, np.ndarray]:
    """Microstate ``k`` (0 where dead) and live mask of every step ``ti`` and trial, as
    ``(len(ti), B)`` arrays. ``paid`` marks the trials whose reward is not 0: only those
    shift their grid with ``reward_closes_microstate``."""
    dt, micro = params.dt, params.micro_t
    horizon_steps = int(np.ceil(params.horizon / dt - 1e-9))
    age = ti[:, None] - onset[None, :]
    live = (age >= 0) & (age < horizon_steps)
    if params.trace_end == "reward":
        live &= ti[:, None] < rstep[None, :]
    kk = np.floor(age * dt / micro + 1e-9).astype(np.int64)
    if params.reward_closes_microstate and params.trace_end == "horizon":
        base = np.floor((rstep - onset - 1) * dt / micro + 1e-9).astype(np.int64) + 1
        post = ti[:, None] - rstep[None, :]
        shifted = (post >= 0) & paid[None, :] & (rstep > onset)[None, :]
        ks = base[None, :] + np.floor(np.maximum(post, 0) * dt / micro + 1e-9).astype(np.int64)
        kk = np.where(shifted, ks, kk)
        live &= kk < K
    k = np.where(live, kk, 0)
    return np.minimum(k, K - 1), live


def _compute_maps(keys: list[tuple[int, int, bool]], K: int, params: DopamineParams) -> None:
    """Affine maps of the trials ``keys`` = ``(n, rt, paid)`` (onset at step 0, reward at
    step ``rt``, ``n`` steps), stored in :data:`_MAPS`.

    With the features fixed, one trial is linear in the initial weights and the reward:
    the traces ``e`` do not depend on ``w``, ``V`` is linear in ``w``, ``δvr`` linear in
    ``V`` and ``r``, and ``Δw = αv δvr e``. So ``w_after = T [w_before; r]`` with ``T`` of
    shape ``(K, K+1)``. ``T`` is found by running the step equations on the coefficients
    of every basis input at once: ``W`` holds those of ``w``, ``dvr`` and ``V`` those of
    ``δvr`` and ``V``; the operations are the step loop's, in the same order.
    """
    by_n: dict[int, list[tuple[int, int, bool]]] = {}
    for key in keys:
        by_n.setdefault(key[0], []).append(key)
    pk = _params_key(K, params)
    a_d = params.dt / params.tau_delta
    keep = 1.0 - a_d
    lam = params.lam_step
    g_in = params.trace_gain
    alpha = params.alpha_v
    for n, group in by_n.items():
        G = len(group)
        rt = np.array([g[1] for g in group], dtype=np.int64)
        paid = np.array([g[2] for g in group], dtype=bool)
        k, live = features(np.arange(n), np.zeros(G, dtype=np.int64), rt, paid, K, params)
        lf = live.astype(float)
        W = np.zeros((G, K, K + 1))
        W[:, np.arange(K), np.arange(K)] = 1.0
        e = np.zeros((G, K))
        dvr = np.zeros((G, K + 1))
        V_prev = np.zeros((G, K + 1))
        rows = np.arange(G)
        k_prev = np.zeros(G, dtype=np.int64)
        live_prev = np.zeros(G)
        rew = (rt[None, :] == np.arange(n)[:, None]) & paid[None, :]
        top = np.where(paid & (rt >= 1) & (rt < n), params.closing_topup(rt), 0.0)
        for i in range(n):
            V = W[rows, k[i]] * lf[i][:, None]
            x = V - V_prev
            x[:, K] += rew[i]
            x *= a_d
            dvr *= keep
            dvr += x
            e *= lam
            e[rows, k_prev] += g_in * live_prev
            if rew[i].any():
                e[rows, k_prev] += top * rew[i] * live_prev
            k_prev = k[i]
            live_prev = lf[i]
            W += alpha * e[:, :, None] * dvr[:, None, :]
            V_prev = V
        for j, key in enumerate(group):
            if len(_MAPS) >= _MAPS_SIZE:
                _MAPS.pop(next(iter(_MAPS)))
            _MAPS[(key, pk)] = W[j].copy()


def _keys(
    onset: np.ndarray, rstep: np.ndarray, reward: np.ndarray, steps: int, tail: int | None, params: DopamineParams
) -> list[tuple[int, int, bool]]:
    """``(n, rt, paid)`` of each lane relative to its onset; ``n`` follows the step loop's
    end rule for a single lane (``tail`` steps after its trace ends)."""
    horizon_steps = int(np.ceil(params.horizon / params.dt - 1e-9))
    last = rstep if params.trace_end == "reward" else onset + horizon_steps
    end = np.full(onset.shape, steps) if tail is None else np.minimum(steps, last + 1 + tail)
    return [(int(end[b] - onset[b]), int(rstep[b] - onset[b]), bool(reward[b] != 0)) for b in range(onset.size)]


def _maps_for(keys: list[tuple[int, int, bool]], K: int, params: DopamineParams) -> list[np.ndarray]:
    pk = _params_key(K, params)
    missing = [key for key in dict.fromkeys(keys) if (key, pk) not in _MAPS]
    if missing:
        _compute_maps(missing, K, params)
    return [_MAPS[(key, pk)] for key in keys]


def prepare_maps(reward_steps: Iterable[int], steps: int, tail: int | None, K: int, params: DopamineParams) -> None:
    """Compute in one batch the affine maps of paid trials with the onset at step 0 and
    the reward at each of ``reward_steps`` (a cache warm-up: results never depend on it)."""
    rs = np.asarray(list(reward_steps), dtype=np.int64)
    _maps_for(_keys(np.zeros_like(rs), rs, np.ones(rs.size), steps, tail, params), K, params)


def _affine(
    ws: np.ndarray,
    onset: np.ndarray,
    rstep: np.ndarray,
    reward: np.ndarray,
    steps: int,
    tail: int | None,
    params: DopamineParams,
) -> np.ndarray:
    """Weights after one learning trial per lane, from the (cached) affine maps."""
    K = ws.shape[1]
    T = np.stack(_maps_for(_keys(onset, rstep, reward, steps, tail, params), K, params))
    out: np.ndarray = np.einsum("bij,bj->bi", T[:, :, :K], ws)
    out += T[:, :, K] * reward[:, None]
    return out


def run_trials(
    ws: np.ndarray,
    onset: np.ndarray,
    reward_step: np.ndarray,
    reward: np.ndarray,
    pleasure_in: np.ndarray,
    steps: int,
    params: DopamineParams,
    learn: bool = True,
    record: bool = False,
    beta: np.ndarray | float = 1.0,
    phi: np.ndarray | float = 1.0,
    tail: int | None = None,
    closed_form: bool = False,
) -> TrialsOutput:
    """Run ``B`` trials; ``onset``/``reward_step`` are step indices (``t = i * dt``).

    ``reward`` is each trial's total reward at ``reward_step`` (weighted deficit reduction
    plus external reward), ``pleasure_in`` its weighted deficit reduction ``Σ Δd γ``.
    Without ``record`` the loop stops ``tail`` steps after the last trace ends (the reward
    with ``trace_end: reward``, the horizon otherwise); the learning left in the decaying
    eligibility tail after that is dropped (with the defaults it is below 1e-6 of a
    weight after 20 steps). ``tail=None`` runs all ``steps``.

    ``closed_form=True`` (learning, not recording) applies to each lane the affine map of
    its trial (:func:`_compute_maps`), cached per feature sequence relative to the onset;
    it pays off when the same sequences recur, as in selection training (one per delay).
    The choice is the caller's, never the cache's, and a map equals the step loop up to
    float rounding (~1e-14), so results never depend on what ran before.

    Public API::

        out = run_trials(ws, onset, reward_step, reward, pleasure_in, steps, params,
                         learn=True, record=False, beta=1.0, phi=1.0, tail=None,
                         closed_form=False)
        out.ws                 (B, K) weights after the trials (a new array)
        out.delays             (B,) RT - ST in seconds
        out.t, out.dreg, out.v, out.V, out.dvr, out.p   (steps,) / (B, steps) when record
    """
    ws = np.array(ws, dtype=float)
    B, K = ws.shape
    onset = np.asarray(onset, dtype=np.int64).reshape(B)
    rstep = np.asarray(reward_step, dtype=np.int64).reshape(B)
    reward = np.asarray(reward, dtype=float).reshape(B)
    dt = params.dt
    horizon_steps = int(np.ceil(params.horizon / dt - 1e-9))
    last = rstep.max() if params.trace_end == "reward" else (onset + horizon_steps).max()
    end = steps if (record or tail is None) else min(steps, int(last) + 1 + tail)
    start = int(max(0, onset.min()))

    # features of every step, precomputed: k (clipped at 0) and a live mask
    ti = np.arange(start, end)
    k, live = features(ti, onset, rstep, reward != 0, K, params)
    livef = live.astype(float)
    R = np.where(ti[:, None] == rstep[None, :], reward[None, :], 0.0)
    # the microstate a first reward closes enters the trace as a whole one (closing_topup)
    top = np.where((reward != 0) & (rstep > onset), params.closing_topup(rstep - onset), 0.0)
    closes: np.ndarray = (R != 0) & (top[None, :] != 0)
    # (np.asarray: numpy's stubs allow a scalar for any(axis=1); a 2-D mask gives its rows)
    has_top: list[bool] = np.asarray(closes.any(axis=1)).tolist()
    k_eff = int(k.max()) + 1 if live.any() else 1  # columns any trace can reach

    rows = np.arange(B)
    wk = ws[:, :k_eff]
    e = np.zeros((B, k_eff))
    dvr = np.zeros(B)
    V_prev = np.zeros(B)
    a_d = dt / params.tau_delta
    lam = params.lam_step
    g_in = params.trace_gain
    alpha = params.alpha_v
    n = end - start
    if record:
        V_rec = np.zeros((steps, B))
        dvr_rec = np.zeros((steps, B))
    if closed_form and learn and not record and bool((rstep >= onset).all()):
        # each lane's trial is an affine map of its weights and reward (see _compute_maps)
        ws = _affine(ws, onset, rstep, reward, steps, tail, params)
        return TrialsOutput(ws=ws, delays=(rstep - onset) * dt)
    k_prev = np.zeros(B, dtype=np.int64)
    live_prev = np.zeros(B)
    # Every lane in the same microstate at every step (the usual case): one column,
    # so plain slices replace fancy indexing. Columns above the highest microstate reached
    # so far have e = 0 exactly and are skipped (adding 0 changes nothing).
    aligned = bool((k == k[:, :1]).all())  # with the grid shifted by rewards, not always
    kcol = k.max(axis=1).tolist()
    all_live: list[bool] = np.asarray(live.all(axis=1)).tolist()  # (as has_top)
    has_r = (R != 0).any(axis=1).tolist()
    keep = 1.0 - a_d
    kc_prev = 0
    prev_all = False
    kmax = 0
    for i in range(n):
        if aligned:
            kc = kcol[i]
            V = wk[:, kc].copy() if all_live[i] else wk[:, kc] * livef[i]
        else:
            ki = k[i]
            V = wk[rows, ki] * livef[i]
        x = V - V_prev
        if has_r[i]:
            x += R[i]
        x *= a_d
        dvr *= keep
        dvr += x
        if aligned:
            kmax = max(kmax, kc)
            cols = slice(0, kmax + 1)
            ec = e[:, cols]
            ec *= lam
            if prev_all:
                e[:, kc_prev] += g_in
            else:
                e[:, kc_prev] += g_in * live_prev
            if has_top[i]:
                e[:, kc_prev] += top * closes[i] * live_prev
            kc_prev = kc
            prev_all = all_live[i]
            if learn:
                wk[:, cols] += (alpha * dvr)[:, None] * ec
        else:
            e *= lam
            e[rows, k_prev] += g_in * live_prev
            if has_top[i]:
                e[rows, k_prev] += top * closes[i] * live_prev
            k_prev = ki
            if learn:
                wk += (alpha * dvr)[:, None] * e
        V_prev = V
        live_prev = livef[i]
        if record:
            V_rec[start + i] = V
            dvr_rec[start + i] = dvr
    ws[:, :k_eff] = wk
    delays = (rstep - onset) * dt
    out = TrialsOutput(ws=ws, delays=delays)
    if not record:
        return out

    # quantities that do not feed back: v, p, Δ, δreg
    t_all = np.arange(steps)
    v = np.zeros((steps, B))
    p = np.zeros((steps, B))
    vi = np.zeros(B)
    pi = np.zeros(B)
    a_v = dt / params.tau
    pin = np.asarray(pleasure_in, dtype=float).reshape(B)
    beta_b = np.broadcast_to(np.asarray(beta, dtype=float), (B,))
    for i in range(steps):
        vi = vi + a_v * (V_rec[i] - vi)
        v[i] = vi
        gain = (t_all[i] == rstep) & (pin > 0)
        pi = np.where(gain, pi + pin * params.s * beta_b, np.maximum(0.0, pi - params.k))
        p[i] = pi
    delta = np.clip(t_all[:, None] - onset[None, :], 0, None)
    delta = np.minimum(delta, (rstep - onset)[None, :]) * dt
    phi_b = np.broadcast_to(np.asarray(phi, dtype=float), (B,))
    phi_t = np.where(t_all[:, None] >= onset[None, :], phi_b[None, :], 1.0)
    dreg = (dvr_rec + p) * params.eta**delta * phi_t
    out.t = t_all * dt
    out.dreg, out.v, out.V, out.dvr, out.p = dreg.T, v.T, V_rec.T, dvr_rec.T, p.T
    return out
