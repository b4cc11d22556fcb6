"""Action selection (docs/model.md §7): candidates, motivation, hysteresis, seeded exploration.

Input per action (order of ``config.processes``): its motivation ``M_a``
(:meth:`minibus.model.dopamine.DopamineEngine.motivation`), whether it is a candidate
(:func:`candidates`, the configured rule), its deficit and whether its channel never paid
out. :meth:`Arbiter.decide` returns the index of the action to run, or ``None`` to idle:
hysteresis first, then the greedy choice, then ε-greedy or softmax exploration (the
rules in :class:`Arbiter`'s docstring); :func:`choose_batch` is the vectorised free
choice used in training. Every random draw comes from the ``numpy.random.Generator``
passed in. No bus.
"""

from __future__ import annotations

import numpy as np

from minibus.model.config import ArbiterParams, ModelConfig


def candidates(config: ModelConfig, deficits: np.ndarray, perceived: np.ndarray) -> np.ndarray:
    """The actions that may run now (docs/model.md §7): stimulus perceived and, by default
    (``arbiter.candidates: own_deficit``, the paper's §2.3), the action's own deficit
    active; with ``any_deficit``, any deficit active. The same rule as
    :meth:`~minibus.model.dopamine.DopamineEngine.motivation`, for callers without an
    engine (an oracle policy)."""
    active: np.ndarray = np.asarray(deficits, float) > config.homeostasis.activation_threshold
    perceived = np.asarray(perceived, bool)
    mask: np.ndarray = perceived & (bool(active.any()) if config.arbiter.candidates == "any_deficit" else active)
    return mask


def choose_batch(
    M: np.ndarray,
    candidates: np.ndarray,
    deficits: np.ndarray,
    untried: np.ndarray,
    rng: np.random.Generator | None,
    kind: str = "epsilon",
    epsilon: float = 0.0,
    temperature: float = 1.0,
) -> np.ndarray:
    """Free choice for ``B`` independent decisions; arrays are ``(B, A)``. -1 is idle."""
    M = np.atleast_2d(np.asarray(M, dtype=float))
    cand = np.atleast_2d(np.asarray(candidates, dtype=bool))
    d = np.atleast_2d(np.asarray(deficits, dtype=float))
    untried = np.atleast_2d(np.asarray(untried, dtype=bool))
    B, A = M.shape
    explorable = cand & (untried | (M >= 0))
    # greedy: highest M > 0, ties to the larger deficit (lexicographic on (M, d))
    ok = cand & (M > 0)
    score = np.where(ok, M, -np.inf)
    best = score.max(axis=1, keepdims=True)
    tied = ok & (score == best)
    d_t = np.where(tied, d, -np.inf)
    greedy = np.where(ok.any(axis=1), np.argmax(d_t, axis=1), -1)
    if rng is None:
        return greedy
    if kind == "epsilon":
        if epsilon <= 0:
            return greedy
        explore = rng.random(B) < epsilon
        u = rng.random((B, A))
        pick = np.argmax(np.where(explorable, u, -1.0), axis=1)
        has = explorable.any(axis=1)
        return np.where(explore & has, pick, greedy)
    if kind == "softmax":
        z = np.where(explorable, M / temperature, -np.inf)
        z = np.concatenate([z, np.zeros((B, 1))], axis=1)  # last column: idle
        z -= z.max(axis=1, keepdims=True)
        prob = np.exp(z)
        prob /= prob.sum(axis=1, keepdims=True)
        cum = np.cumsum(prob, axis=1)
        u = rng.random((B, 1))
        idx = np.minimum((cum < u).sum(axis=1), A)
        return np.where(idx == A, -1, idx)
    raise ValueError(f"unknown exploration {kind!r}")


class Arbiter:
    """Chooses the action to run, or None to idle.

    Inputs per action (order of ``config.processes``): the motivation intensity ``M_a``
    (:meth:`minibus.model.dopamine.DopamineEngine.motivation`), the candidate mask
    (:func:`candidates`: stimulus perceived and the action's own deficit active, or with
    ``arbiter.candidates: any_deficit`` at least one active deficit), the deficit the action
    reduces, and the channels that never paid out (``untried``).

    Rules, in order:

    * Hysteresis: a running action keeps the floor while its stimulus is perceived and its
      deficit is above 0, unless another candidate's ``M`` beats it by ``margin``.
    * Greedy: otherwise the candidate with the highest ``M > 0`` wins, ties going to the
      larger deficit; with none above 0 the robot idles.
    * Exploration (only when choosing a new action): ``epsilon`` - with probability ε a
      uniform pick among the candidates that are untried or have ``M >= 0`` (a learned
      negative value is never explored); ``softmax`` - a pick among those candidates and
      "idle" (score 0) with probabilities ∝ exp(M / temperature).

    Public API::

        candidates(config, deficits, perceived) -> (A,) bool   # the configured candidate rule
        arb = Arbiter(config.arbiter)
        arb.decide(motivation, candidates, deficits, running=None, rng=None,
                   untried=None, perceived=None, explore=True) -> action index | None
        choose_batch(M, candidates, deficits, untried, rng, kind, epsilon, temperature)
            -> (B,) int array, -1 for idle       # vectorised free choice, used in training

    Every random draw comes from the ``numpy.random.Generator`` passed in.
    """

    def __init__(self, params: ArbiterParams):
        self.params = params

    def decide(
        self,
        motivation: np.ndarray,
        candidates: np.ndarray,
        deficits: np.ndarray,
        running: int | None = None,
        rng: np.random.Generator | None = None,
        untried: np.ndarray | None = None,
        perceived: np.ndarray | None = None,
        explore: bool = True,
    ) -> int | None:
        M = np.asarray(motivation, dtype=float)
        cand = np.asarray(candidates, dtype=bool)
        d = np.asarray(deficits, dtype=float)
        seen = cand if perceived is None else np.asarray(perceived, dtype=bool)
        untried = np.zeros_like(cand) if untried is None else np.asarray(untried, bool)
        if running is not None and seen[running] and d[running] > 0:
            others = cand.copy()
            others[running] = False
            beats = others & (M > M[running] + self.params.margin)
            if not beats.any():
                return running
            score = np.where(beats, M, -np.inf)
            top = beats & (score == score.max())
            return int(np.argmax(np.where(top, d, -np.inf)))
        p = self.params
        choice = choose_batch(
            M[None],
            cand[None],
            d[None],
            untried[None],
            rng if explore else None,
            p.exploration,
            p.epsilon,
            p.temperature,
        )[0]
        return None if choice < 0 else int(choice)
