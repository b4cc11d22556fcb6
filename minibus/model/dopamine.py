"""The dopamine engine (docs/model.md §2-6; paper Eq. 4-11). Pure numpy, no bus, no global RNG.

:class:`DopamineEngine` holds the learned knowledge (one gain vector per (situation,
action) channel, ``w`` of shape ``(2**n, A, K)``, and the delay statistics) and the
running state of one slot per action. Each :meth:`DopamineEngine.step` takes what is
perceived, the deficits, the reductions the actions achieved and the external rewards of
one step, and returns a :class:`Telemetry` per action (δreg, value, expected reward,
pleasure, φ, discount, motivation, ...); :meth:`DopamineEngine.motivation` gives the
arbiter's inputs. The order of the step's updates and the equations are in the class
docstring. The vectorised kernel (:class:`SlotState`, :func:`close_traces`,
:func:`open_traces`, :func:`advance`) is shared with batch training
(:mod:`minibus.experiments.selection`). Inputs of the wrong
shape raise ``ValueError``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from minibus.model.config import DopamineParams, ModelConfig


@dataclass
class SlotState:
    """Running state of ``m`` slots with ``K`` microstates each (explicit, copyable)."""

    ch: np.ndarray  # (m,) int64, flat channel index S*A + a, -1 when unbound
    live: np.ndarray  # (m,) bool, trace alive (features on)
    start: np.ndarray  # (m,) ST, onset time of the current trace
    reward_time: np.ndarray  # (m,) RT of the current trace, nan before its first reward
    k_prev: np.ndarray  # (m,) int64, microstate of x(t-1), -1 when x(t-1) = 0
    V_prev: np.ndarray  # (m,) V(t-1)
    v: np.ndarray  # (m,) expected reward (Eq. 4)
    dvr: np.ndarray  # (m,) reward dopamine (Eq. 5)
    p: np.ndarray  # (m,) pleasure (Eq. 8)
    phi: np.ndarray  # (m,) habituation of the current trace
    delta: np.ndarray  # (m,) Δ = min(t, RT) - ST
    grid_origin: np.ndarray  # (m,) microstates count from here (ST, or RT if it closes one)
    grid_base: np.ndarray  # (m,) int64, microstate index at grid_origin
    closing: np.ndarray  # (m,) trace input owed to the microstate a reward just closed
    e: np.ndarray  # (m, K) eligibility traces (Eq. 7)
    ws: np.ndarray  # (m, K) working copy of the bound channel's w

    @classmethod
    def zeros(cls, m: int, n_micro: int) -> SlotState:
        return cls(
            ch=np.full(m, -1, dtype=np.int64),
            live=np.zeros(m, dtype=bool),
            start=np.zeros(m),
            reward_time=np.full(m, np.nan),
            k_prev=np.full(m, -1, dtype=np.int64),
            V_prev=np.zeros(m),
            v=np.zeros(m),
            dvr=np.zeros(m),
            p=np.zeros(m),
            phi=np.ones(m),
            delta=np.zeros(m),
            grid_origin=np.zeros(m),
            grid_base=np.zeros(m, dtype=np.int64),
            closing=np.zeros(m),
            e=np.zeros((m, n_micro)),
            ws=np.zeros((m, n_micro)),
        )

    def copy(self) -> SlotState:
        return SlotState(**{k: v.copy() for k, v in self.__dict__.items()})


def close_traces(st: SlotState, t: float, r: np.ndarray, ended: np.ndarray, p: DopamineParams) -> np.ndarray:
    """Step 1: Δ bookkeeping, first rewards, ends and horizon expiry.

    Returns the mask of slots whose trace got its first reward at ``t`` (their delay is
    ``st.delta``)."""
    pending = st.live & np.isnan(st.reward_time)
    st.delta = np.where(pending, t - st.start, st.delta)
    newly: np.ndarray = pending & (r != 0)
    st.reward_time = np.where(newly, t, st.reward_time)
    if p.reward_closes_microstate and p.trace_end == "horizon" and newly.any():
        # the reward step opens the microstate after the one of the step before it
        before = st.grid_base + np.floor((t - p.dt - st.grid_origin) / p.micro_t + 1e-9)
        st.grid_base = np.where(newly, before.astype(np.int64) + 1, st.grid_base)
        st.grid_origin = np.where(newly, t, st.grid_origin)
        rel = np.round((t - st.start) / p.dt).astype(np.int64)
        st.closing = np.where(newly, p.closing_topup(rel), 0.0)
    if p.trace_end == "reward":
        st.live &= ~ended
    else:  # only an episode abandoned before any reward ends its trace early
        st.live &= ~(ended & np.isnan(st.reward_time))
    st.live &= (t - st.start) < p.horizon - 1e-9
    st.live &= microstate(st, t, p) < st.e.shape[1]
    return newly


def microstate(st: SlotState, t: float, p: DopamineParams) -> np.ndarray:
    """Microstate index each slot's trace is in at time ``t`` (meaningful while live)."""
    k: np.ndarray = st.grid_base + np.floor((t - st.grid_origin) / p.micro_t + 1e-9).astype(np.int64)
    return k


def open_traces(
    st: SlotState,
    slots: np.ndarray,
    channels: np.ndarray,
    t: float,
    phi: np.ndarray,
    w_flat: np.ndarray,
) -> None:
    """Step 2: start traces in ``slots`` for ``channels`` (flat indices) at time ``t``.

    A slot bound to another channel restarts its running state and loads that channel's
    weights; a slot re-triggered on its own channel keeps its state (the old trace is
    abandoned and the new one starts at microstate 0)."""
    slots = np.asarray(slots, dtype=np.int64)
    channels = np.asarray(channels, dtype=np.int64)
    rebind = st.ch[slots] != channels
    if rebind.any():
        j = slots[rebind]
        for name in ("V_prev", "v", "dvr", "p"):
            getattr(st, name)[j] = 0.0
        st.k_prev[j] = -1
        st.closing[j] = 0.0
        st.e[j] = 0.0
        st.ws[j] = w_flat[channels[rebind]]
        st.ch[j] = channels[rebind]
    st.live[slots] = True
    st.start[slots] = t
    st.reward_time[slots] = np.nan
    st.delta[slots] = 0.0
    st.phi[slots] = phi
    st.grid_origin[slots] = t
    st.grid_base[slots] = 0


_ROWS: dict[int, np.ndarray] = {}


def _rows(m: int) -> np.ndarray:
    rows = _ROWS.get(m)
    if rows is None:
        rows = _ROWS[m] = np.arange(m)
        rows.flags.writeable = False
    return rows


def advance(
    st: SlotState,
    t: float,
    r: np.ndarray,
    pleasure_in: np.ndarray,
    beta: np.ndarray | float,
    p: DopamineParams,
    learn: bool,
) -> tuple[np.ndarray, np.ndarray]:
    """Step 3: the equations of one step for every slot. Returns ``(V, δreg)``."""
    m, n_micro = st.e.shape
    rows = _rows(m)
    k = np.where(st.live, microstate(st, t, p), -1)
    k = np.minimum(k, n_micro - 1)
    V = np.where(k >= 0, st.ws[rows, np.maximum(k, 0)], 0.0)
    st.v += p.dt / p.tau * (V - st.v)
    eps = r + V - st.V_prev
    st.dvr += p.dt / p.tau_delta * (eps - st.dvr)
    st.e *= p.lam_step
    had = st.k_prev >= 0
    st.e[rows[had], st.k_prev[had]] += p.trace_gain
    if st.closing.any():  # the microstate a reward closed counts as a whole one
        st.e[rows[had], st.k_prev[had]] += st.closing[had]
        st.closing[:] = 0.0
    if learn:
        st.ws += (p.alpha_v * st.dvr)[:, None] * st.e
    st.V_prev = V
    st.k_prev = k
    st.p = np.where(pleasure_in > 0, st.p + pleasure_in * p.s * beta, np.maximum(0.0, st.p - p.k))
    dreg = (st.dvr + st.p) * p.eta**st.delta * st.phi
    return V, dreg


def record_delays(mean_flat: np.ndarray, count_flat: np.ndarray, channels: np.ndarray, delays: np.ndarray) -> None:
    """Running mean of onset-to-reward delays; ``channels`` must be distinct."""
    count_flat[channels] += 1
    mean_flat[channels] += (delays - mean_flat[channels]) / count_flat[channels]


@dataclass
class Telemetry:
    """One step's output, one entry per action (order of ``actions``)."""

    t: float
    situation: int
    actions: list[str]
    dreg: np.ndarray
    v: np.ndarray
    V: np.ndarray
    dvr: np.ndarray
    p: np.ndarray
    phi: np.ndarray
    discount: np.ndarray
    live: np.ndarray
    candidate: np.ndarray
    motivation: np.ndarray
    untried: np.ndarray
    fields: tuple[str, ...] = field(
        default=(
            "dreg",
            "v",
            "V",
            "dvr",
            "p",
            "phi",
            "discount",
            "live",
            "candidate",
            "motivation",
            "untried",
        ),
        repr=False,
    )

    def as_dict(self) -> dict[str, dict[str, float | bool]]:
        """``{action: {"dreg": ..., "v": ..., ..., "live": bool, ...}}`` (JSON-ready)."""
        out: dict[str, dict[str, float | bool]] = {}
        for i, a in enumerate(self.actions):
            row: dict[str, float | bool] = {}
            for f in self.fields:
                x = getattr(self, f)[i]
                row[f] = bool(x) if isinstance(x, np.bool_) else float(x)
            out[a] = row
        return out


class DopamineEngine:
    """The robot's dopamine model, driven one step at a time.

    Channels and slots
    ------------------
    A *channel* is a (situation, action) pair; situation ``S`` is the bit set of active
    deficits (bit ``i`` for process ``i``), so there are ``2**n * A`` channels. Their gain
    vectors live in one array ``w`` of shape ``(2**n, A, K)``, with the delay statistics
    ``delay_mean``/``delay_count`` of shape ``(2**n, A)``. Those arrays are the learned
    knowledge (what :mod:`minibus.model.persistence` saves).

    The running state (``v``, ``δvr``, trace ``e``, pleasure ``p``, ``V(t-1)``, ``φ``, ``Δ``)
    lives in *slots*, not in channels: the engine has one slot per action. A stimulus onset
    binds its action's slot to the channel of the current situation and starts a trace; the
    slot keeps a working copy of that channel's ``w`` and writes it back after every step.
    A step therefore costs O(A·K) whatever the number of situations: the 2**n channels are
    never swept (this removes the paper's computational-cost limitation). When a slot is bound
    to a different channel its running state restarts at zero (a channel idle since its last
    trace has, up to a vanishing tail, no running state).

    One step (time ``t``, ``dt`` seconds), per slot, in this order:

    1. close: while a trace is live and unrewarded, ``Δ = t − ST``; the first step with a
       non-zero reward ``r`` sets ``RT = t`` (``Δ`` then stays ``RT − ST``) and records the
       delay in the channel's running mean. A trace whose age reached the horizon stops;
       with ``trace_end: reward`` a trace whose action ended (``ended``) stops too, with
       ``trace_end: horizon`` (default) only one abandoned before any reward does. From the
       step a trace stops, ``x = 0``. With ``reward_closes_microstate`` the first reward
       starts a new microstate (the one after that of the step before the reward), and the
       microstate it closes enters the trace as a whole one (``closed_microstate_trace``).
    2. onsets: a rising edge of a stimulus binds its action's slot to channel (S(t), a),
       with ``φ`` from the reward memory (the stimulus of the last reward, for
       ``memory_window`` seconds: same stimulus → ``phi_congruent``, another →
       ``phi_inconsistent``, none → 1).
    3. advance (:func:`advance`)::

           x(t)   one-hot at k = floor((t − ST)/micro_t) while the trace is live, else 0
                  (with reward_closes_microstate, k = k(RT−1) + 1 + floor((t − RT)/micro_t)
                  from the first reward RT on)
           V(t)   = w · x(t)
           v     += dt/τ (V − v)
           ε      = r + V(t) − V(t−1)           V(t−1) kept as state (pre-update readout)
           δvr   += dt/τδ (ε − δvr)
           e      = λs e + g x(t−1)       λs = λ^(dt/micro_t) (trace_decay: microstate) or λ;
                                          g = 1 (trace_input: unit) or dt/τδ
           w     += αv δvr e                     (only when learning is on)
           p      = p + s·β·Σ Δd γ   if this step reduced a deficit, else max(0, p − k)
           δreg   = (δvr + p) · η^Δ · φ

    Rewards: ``r`` of action ``a`` is ``Δd_a · γ_a`` with ``γ = 1 + d/vmax`` (``d`` the
    deficit before the step) plus the signed external reward (a caress ``+c``, a hit ``−h``).

    Public API::

        eng = DopamineEngine(config, learning=True)
        tel = eng.step(perceived, deficits, reduction=None, external=None, beta=None, ended=None)
            perceived  bool (A,)    stimulus i perceived now (order of config.processes)
            deficits   float (n,)   deficits at the start of the step (situation and γ)
            reduction  float (n,)   Δd_i achieved by the actions this step (>= 0)
            external   float (A,)   signed external reward per action this step
            beta       float or (A,) user preference per stimulus (default users.default_beta)
            ended      bool (A,)    action episode over (reward delivered / abandoned); by
                                    default none (trace_end: reward - the rewarded step)
        tel: Telemetry  arrays per action: dreg, v, V, dvr, p, phi, discount, live,
                        candidate, motivation, untried; tel.as_dict() -> {action: {...}}
        eng.motivation(deficits, perceived) -> (M, candidates, untried)   # docs/model.md §7
            candidates: stimulus perceived and the action's own deficit active
            (arbiter.candidates: own_deficit) or any deficit active (any_deficit)
        eng.anticipation(deficits) -> M per action if its stimulus appeared now
        eng.learning = False              # frozen inference / test rounds
        eng.reset_episode()               # clear running state and time, keep w and delays
        eng.w, eng.delay_mean, eng.delay_count   # learned arrays; eng.set_knowledge(...)

    The vectorised kernel (:class:`SlotState`, :func:`close_traces`, :func:`open_traces`,
    :func:`advance`) is shared with batch training (``minibus.experiments.selection``).
    """

    def __init__(self, config: ModelConfig, learning: bool = True):
        self.config = config
        self.params: DopamineParams = config.dopamine
        self.actions = config.action_names
        self.stimuli = config.stimulus_names
        self.n = config.n
        self.A = config.n
        self.K = self.params.n_micro
        self.threshold = config.homeostasis.activation_threshold
        self.learning = learning
        self._bits = np.left_shift(1, np.arange(self.n, dtype=np.int64))
        self._actions = np.arange(self.A)
        self.w = np.zeros((2**self.n, self.A, self.K))
        self.delay_mean = np.zeros((2**self.n, self.A))
        self.delay_count = np.zeros((2**self.n, self.A), dtype=np.int64)
        self.reset_episode()

    # -- state ---------------------------------------------------------------------------
    def reset_episode(self) -> None:
        """Clear the running state, the reward memory and the clock; keep the knowledge."""
        self.state = SlotState.zeros(self.A, self.K)
        self.step_index = 0
        self.prev_perceived = np.zeros(self.A, dtype=bool)
        self.memory_stimulus = -1
        self.memory_time = -np.inf

    @property
    def t(self) -> float:
        return self.step_index * self.params.dt

    def set_knowledge(self, w: np.ndarray, delay_mean: np.ndarray, delay_count: np.ndarray) -> None:
        """Replace the learned arrays (shapes checked) and reload bound slots."""
        for name, arr, shape in (
            ("w", w, self.w.shape),
            ("delay_mean", delay_mean, self.delay_mean.shape),
            ("delay_count", delay_count, self.delay_count.shape),
        ):
            if np.shape(arr) != shape:
                raise ValueError(f"{name} has shape {np.shape(arr)}, expected {shape}")
        self.w = np.array(w, dtype=float)
        self.delay_mean = np.array(delay_mean, dtype=float)
        self.delay_count = np.array(delay_count, dtype=np.int64)
        bound = self.state.ch >= 0
        self.state.ws[bound] = self.w.reshape(-1, self.K)[self.state.ch[bound]]

    def situation(self, deficits: np.ndarray) -> int:
        """Situation index of ``deficits``: bit i set when deficit i is active."""
        return int((np.asarray(deficits) > self.threshold) @ self._bits)

    def phi_now(self, t: float | None = None) -> np.ndarray:
        """φ that an onset of each stimulus would get at time ``t`` (default: now)."""
        t = self.t if t is None else t
        phi = np.ones(self.A)
        if self.memory_stimulus >= 0 and 0.0 <= t - self.memory_time < self.params.memory_window:
            phi[:] = self.params.phi_inconsistent
            phi[self.memory_stimulus] = self.params.phi_congruent
        return phi

    # -- one step ------------------------------------------------------------------------
    def step(
        self,
        perceived: np.ndarray,
        deficits: np.ndarray,
        reduction: np.ndarray | None = None,
        external: np.ndarray | None = None,
        beta: np.ndarray | float | None = None,
        ended: np.ndarray | None = None,
    ) -> Telemetry:
        prm = self.params
        t = self.t
        A = self.A
        perceived = np.asarray(perceived, dtype=bool).reshape(A)
        deficits = np.asarray(deficits, dtype=float).reshape(self.n)
        red = np.zeros(A) if reduction is None else np.asarray(reduction, float).reshape(A)
        ext = np.zeros(A) if external is None else np.asarray(external, float).reshape(A)
        beta = self.config.users.default_beta if beta is None else np.asarray(beta, float)
        gamma = 1.0 + deficits / prm.vmax
        pleasure_in = red * gamma
        r = pleasure_in + ext
        if ended is None:
            ended = (r != 0) if prm.trace_end == "reward" else np.zeros(A, dtype=bool)
        else:
            ended = np.asarray(ended, dtype=bool).reshape(A)
        st = self.state
        w_flat = self.w.reshape(-1, self.K)

        newly = close_traces(st, t, r, ended, prm)
        if newly.any():
            record_delays(
                self.delay_mean.reshape(-1),
                self.delay_count.reshape(-1),
                st.ch[newly],
                st.delta[newly],
            )
        rewarded = np.flatnonzero(r != 0)
        if rewarded.size:
            self.memory_stimulus = int(rewarded[np.argmax(np.abs(r[rewarded]))])
            self.memory_time = t

        S = self.situation(deficits)
        onsets = np.flatnonzero(perceived & ~self.prev_perceived)
        if onsets.size:
            open_traces(st, onsets, S * A + onsets, t, self.phi_now(t)[onsets], w_flat)

        V, dreg = advance(st, t, r, pleasure_in, beta, prm, self.learning)
        bound = st.ch >= 0
        if self.learning and bound.any():
            w_flat[st.ch[bound]] = st.ws[bound]

        self.prev_perceived = perceived
        self.step_index += 1
        M, cand, untried = self._motivation(S, perceived, t)
        return Telemetry(
            t=t,
            situation=S,
            actions=self.actions,
            dreg=dreg,
            v=st.v.copy(),
            V=V,
            dvr=st.dvr.copy(),
            p=st.p.copy(),
            phi=st.phi.copy(),
            discount=prm.eta**st.delta,
            live=st.live.copy(),
            candidate=cand,
            motivation=M,
            untried=untried,
        )

    # -- decision inputs (docs/model.md §7) -------------------------------------------------
    def _motivation(self, S: int, perceived: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        st = self.state
        A = self._actions
        k = np.where(st.live, microstate(st, t, self.params), 0)
        k = np.clip(k, 0, self.K - 1)
        V = self.w[S, A, k]
        p = np.where(st.ch == S * self.A + A, st.p, 0.0)
        phi = np.where(st.live, st.phi, self.phi_now(t))
        M = (V + p) * self.params.eta ** self.delay_mean[S] * phi
        if self.config.arbiter.candidates == "own_deficit":
            cand = np.asarray(perceived, bool) & ((S >> A) & 1).astype(bool)
        else:
            cand = np.asarray(perceived, bool) & (S != 0)
        untried = self.delay_count[S] == 0
        return M, cand, untried

    def motivation(self, deficits: np.ndarray, perceived: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Motivation intensity ``M_a = (V + p) η^D̂ φ`` of every action in the situation of
        ``deficits`` (as of the last step), the candidate mask (stimulus perceived and the
        action's own deficit active, or with ``arbiter.candidates: any_deficit`` at least
        one active deficit) and the never-paid-out mask."""
        return self._motivation(self.situation(deficits), perceived, self.t)

    def anticipation(self, deficits: np.ndarray) -> np.ndarray:
        """``M_a`` each action would have if its stimulus appeared now (microstate 0)."""
        S = self.situation(deficits)
        m: np.ndarray = (self.w[S, :, 0]) * self.params.eta ** self.delay_mean[S] * self.phi_now()
        return m
