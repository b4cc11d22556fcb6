"""Bulk trials: many independent single-trace trials stepped side by side.

The experiments' protocols are made of trials in which one channel sees one stimulus
onset at ``ST`` and one reward at ``RT`` (the trace ends at ``RT``). Channels share no
weights, so ``B`` trials of ``B`` distinct channels advance together as one batch: every
step is a handful of numpy operations on ``(B,)`` and ``(B, K)`` arrays. The equations
and their order are exactly those of :class:`minibus.model.dopamine.DopamineEngine`
(close, onset, advance; ``x(RT) = 0``; the trace built from ``x(t-1)``); a test checks
that both give the same numbers.

Quantities that do not feed back into learning (``v``, pleasure ``p``, ``Δ``, ``δreg``)
are computed after the loop from the recorded ``V`` and ``δvr``, and only when asked.

Public API::

    out = run_trials(ws, onset, reward_step, reward, pleasure_in, steps, params,
                     learn=True, record=False, beta=1.0, phi=1.0, tail=None,
                     closed_form=False)
    out.ws                 (B, K) weights after the trials (a new array)
    out.delays             (B,) RT - ST in seconds
    out.t, out.dreg, out.v, out.V, out.dvr, out.p   (steps,) / (B, steps) when record
"""

from __future__ import annotations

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


_CACHE: dict = {}
_CACHE_SIZE = 4


def _key(k: np.ndarray, live: np.ndarray, K: int, params: DopamineParams) -> tuple:
    return (k.tobytes(), live.tobytes(), K, params.lam, params.alpha_v, params.dt,
            params.tau_delta)


def _linear(k: np.ndarray, live: np.ndarray, wk: np.ndarray, R: np.ndarray,
            params: DopamineParams) -> np.ndarray:
    """Weight change of ``B`` lanes that share one feature sequence, in closed form.

    With the features ``x(i)`` common to all lanes, the eligibility traces ``e(i)`` are
    common too (matrix ``E``), and ``V(i) = V0(i) + αv Σ_{τ<i} δvr(τ) E[τ, k(i)]`` is linear
    in the past ``δvr``. The step equations then read ``(F − a D G) δvr = a (R + D V0)``
    with ``a = dt/τδ``, ``F`` the filter ``δ(i) − (1−a) δ(i−1)``, ``D`` the difference
    and ``G[i, τ] = αv E[τ, k(i)]`` for ``τ < i``: a unit lower-triangular system that
    depends only on the features, so its inverse is computed once and reused by every
    round. The result equals the step-by-step loop up to float rounding (~1e-13)."""
    n = k.size
    key = _key(k, live, wk.shape[1], params)
    cached = _CACHE.get(key)
    if cached is None:
        K = wk.shape[1]
        E = np.zeros((n, K))
        e = np.zeros(K)
        for i in range(n):
            e *= params.lam
            if i > 0 and live[i - 1]:
                e[k[i - 1]] += 1.0
            E[i] = e
        a = params.dt / params.tau_delta
        G = params.alpha_v * (E[:, k].T * live[:, None])  # G[i, τ] = αv E[τ, k(i)] l(i)
        G = np.tril(G, -1)
        DG = G.copy()
        DG[1:] -= G[:-1]
        F = np.eye(n)
        F[np.arange(1, n), np.arange(n - 1)] = -(1.0 - a)
        Minv = np.linalg.inv(F - a * DG)
        cached = (Minv, E, a)
        if len(_CACHE) >= _CACHE_SIZE:
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = cached
    Minv, E, a = cached
    V0 = (wk[:, k] * live[None, :]).T  # (n, B)
    rhs = R.copy()
    rhs += V0
    rhs[1:] -= V0[:-1]
    rhs *= a
    dvr = Minv @ rhs
    return params.alpha_v * (E.T @ dvr)  # (K, B)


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

    ``closed_form=True`` lets a batch whose lanes share one feature sequence (same onset,
    same trace end) be solved as one linear system (:func:`_linear`); it pays off when the
    same sequence recurs (its matrix is cached), as in selection training. The choice is
    the caller's, never the cache's, so results never depend on what ran before."""
    ws = np.array(ws, dtype=float)
    B, K = ws.shape
    onset = np.asarray(onset, dtype=np.int64).reshape(B)
    rstep = np.asarray(reward_step, dtype=np.int64).reshape(B)
    reward = np.asarray(reward, dtype=float).reshape(B)
    dt = params.dt
    micro = params.micro_t
    horizon_steps = int(np.ceil(params.horizon / dt - 1e-9))
    last = rstep.max() if params.trace_end == "reward" else (onset + horizon_steps).max()
    end = steps if (record or tail is None) else min(steps, int(last) + 1 + tail)
    start = int(max(0, onset.min()))

    # features of every step, precomputed: k (clipped at 0) and a live mask
    ti = np.arange(start, end)
    age = ti[:, None] - onset[None, :]
    live = (age >= 0) & (age < horizon_steps)
    if params.trace_end == "reward":
        live &= ti[:, None] < rstep[None, :]
    kk = np.floor(age * dt / micro + 1e-9).astype(np.int64)
    if params.reward_closes_microstate and params.trace_end == "horizon":
        base = np.floor((rstep - onset - 1) * dt / micro + 1e-9).astype(np.int64) + 1
        post = ti[:, None] - rstep[None, :]
        shifted = (post >= 0) & (reward[None, :] != 0) & (rstep > onset)[None, :]
        ks = base[None, :] + np.floor(np.maximum(post, 0) * dt / micro + 1e-9).astype(np.int64)
        kk = np.where(shifted, ks, kk)
        live &= kk < K
    k = np.where(live, kk, 0)
    k = np.minimum(k, K - 1)
    livef = live.astype(float)
    R = np.where(ti[:, None] == rstep[None, :], reward[None, :], 0.0)
    k_eff = int(k.max()) + 1 if live.any() else 1  # columns any trace can reach

    rows = np.arange(B)
    wk = ws[:, :k_eff]
    e = np.zeros((B, k_eff))
    dvr = np.zeros(B)
    V_prev = np.zeros(B)
    a_d = dt / params.tau_delta
    lam = params.lam
    alpha = params.alpha_v
    n = end - start
    if record:
        V_rec = np.zeros((steps, B))
        dvr_rec = np.zeros((steps, B))
    if (closed_form and learn and not record and bool((live == live[:, :1]).all())
            and bool((k == k[:, :1]).all())):
        # every lane sees the same features: the trial is one linear system (see _linear)
        wk += _linear(k[:, 0], live[:, 0], wk, R, params).T
        ws[:, :k_eff] = wk
        return TrialsOutput(ws=ws, delays=(rstep - onset) * dt)
    k_prev = np.zeros(B, dtype=np.int64)
    live_prev = np.zeros(B)
    # All onsets at the same step (the usual case): one microstate column for every lane,
    # so plain slices replace fancy indexing. Columns above the highest microstate reached
    # so far have e = 0 exactly and are skipped (adding 0 changes nothing).
    aligned = bool((onset == onset[0]).all())
    kcol = k.max(axis=1).tolist()
    all_live = live.all(axis=1).tolist()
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
                e[:, kc_prev] += 1.0
            else:
                e[:, kc_prev] += live_prev
            kc_prev = kc
            prev_all = all_live[i]
            if learn:
                wk[:, cols] += (alpha * dvr)[:, None] * ec
        else:
            e *= lam
            e[rows, k_prev] += live_prev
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
