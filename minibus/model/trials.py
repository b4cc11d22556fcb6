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
                     learn=True, record=False, beta=1.0, phi=1.0, tail=None)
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
) -> TrialsOutput:
    """Run ``B`` trials; ``onset``/``reward_step`` are step indices (``t = i * dt``).

    ``reward`` is each trial's total reward at ``reward_step`` (weighted deficit reduction
    plus external reward), ``pleasure_in`` its weighted deficit reduction ``Σ Δd γ``.
    Without ``record`` the loop stops ``tail`` steps after the last reward (learning from
    the eligibility tail is then below float resolution for the default parameters only
    approximately; pass ``tail=None`` to run all ``steps``)."""
    ws = np.array(ws, dtype=float)
    B, K = ws.shape
    onset = np.asarray(onset, dtype=np.int64).reshape(B)
    rstep = np.asarray(reward_step, dtype=np.int64).reshape(B)
    reward = np.asarray(reward, dtype=float).reshape(B)
    dt = params.dt
    micro = params.micro_t
    horizon_steps = int(np.ceil(params.horizon / dt - 1e-9))
    end = steps if (record or tail is None) else min(steps, int(rstep.max()) + 1 + tail)
    start = int(max(0, onset.min()))

    # features of every step, precomputed: k (clipped at 0) and a live mask
    ti = np.arange(start, end)
    age = ti[:, None] - onset[None, :]
    live = (age >= 0) & (ti[:, None] < rstep[None, :]) & (age < horizon_steps)
    k = np.where(live, np.floor(age * dt / micro + 1e-9).astype(np.int64), 0)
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
    k_prev = np.zeros(B, dtype=np.int64)
    live_prev = np.zeros(B)
    # all onsets at the same step (the usual case): one microstate column for every lane,
    # so plain slices replace fancy indexing
    aligned = bool((onset == onset[0]).all())
    kcol = k.max(axis=1) if aligned else None
    kc_prev = 0
    for i in range(n):
        if aligned:
            kc = int(kcol[i])
            V = wk[:, kc] * livef[i]
        else:
            ki = k[i]
            V = wk[rows, ki] * livef[i]
        eps = R[i] + V - V_prev
        dvr += a_d * (eps - dvr)
        e *= lam
        if aligned:
            e[:, kc_prev] += live_prev
            kc_prev = kc
        else:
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
