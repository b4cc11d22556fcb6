"""Well-being regulation (paper §4.6, Fig. 8), with baselines (docs/model.md §8 "wellbeing").

The whole robot loop, one step per second, with the step-at-a-time API the runtime uses:
:class:`~minibus.model.homeostasis.Homeostasis` (all deficits start at
``initial_deficit``), a :class:`~minibus.model.dopamine.DopamineEngine` and the
:class:`~minibus.model.arbiter.Arbiter`. Each step the arbiter decides from the engine's
motivations, the homeostasis steps with the running action, and the engine steps with the
perception and the deficit reductions.

Two simulated users:

``paper``   the paper's experimenter (Fig. 8): when the robot is idle with an active
            deficit it asks for one stimulus (the action of highest anticipated
            motivation, :meth:`DopamineEngine.anticipation`; the action of the largest
            active deficit when none is positive), and the user brings it after a uniform
            delay in [user_delay_min, user_delay_max] s and takes it back when the action is
            over (or after ``user_patience`` s if the robot does not take it).
``several`` the variant where the decision matters: the robot asks in the same way, and
            the user brings what was asked for and also, unasked, each other stimulus
            with ``offer_probability``; it comes only [visit_gap_min, visit_gap_max] s
            after the request and, as the paper's user, takes everything back when the
            action is over (or after ``user_patience`` s). How the robot uses a visit
            (which action, and whether it hands over to another active need once the
            running one is satisfied) decides how much it gets from it.

An action ends on the step its deficit reaches 0; a robot that leaves an action for
another one ends that action's episode (``ended``), and everything shown ends when the
user takes it back.

Candidates follow the paper's rule (§2.3): an action is possible when its stimulus is
perceived and its own deficit is active (:func:`minibus.experiments.common.candidates`).

Policies compared on the same run seeds (``seeds`` runs, seeds drawn from the
experiment's generator) and the same protocol: ``trained`` (the selection protocol's
model, or ``--model``), ``untrained`` (every gain 0), ``random`` (the trained model's
delay statistics with every gain drawn uniform in [0, the trained model's largest
gain]), and ``oracle`` (asks for, and takes, the largest active deficit: the arbiter with
the deficits as motivations; no model). The three models keep learning online when
``learning`` is on.

Metrics: ``wellbeing`` (the trained model on the paper protocol with the experiment's
generator, one value per step, after the step), ``initial`` (before the first step),
``mean_60_300`` (its mean over steps [mean_from, steps)), and ``baselines``:
``{user: {policy: {"means": [...], "mean", "std"}}}`` with ``advantage`` (trained − random
per user, mean over seeds) and ``pass``: the trained model's paper mean >= ``paper_min``
and its ``several`` advantage over random >= ``min_advantage``.
"""

from __future__ import annotations

import copy

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from minibus.experiments.common import Result
from minibus.model.arbiter import Arbiter, candidates
from minibus.model.config import ModelConfig
from minibus.model.dopamine import DopamineEngine
from minibus.model.homeostasis import Homeostasis

POLICIES = ("trained", "untrained", "random", "oracle")
USERS = ("paper", "several")


class WellbeingParams(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    steps: int = Field(300, ge=1)
    train_rounds: int = Field(1000, ge=0)
    initial_deficit: float = Field(50.0, ge=0.0, le=100.0)
    user_delay_min: float = Field(2.0, ge=0.0)
    user_delay_max: float = Field(8.0, ge=0.0)
    user_patience: float = Field(20.0, gt=0.0)
    learning: bool = True
    mean_from: int = Field(60, ge=0)
    seeds: int = Field(10, ge=0)
    offer_probability: float = Field(0.5, gt=0.0, le=1.0)
    visit_gap_min: float = Field(20.0, ge=0.0)
    visit_gap_max: float = Field(40.0, ge=0.0)
    paper_min: float = Field(88.0, ge=0.0, le=100.0)
    min_advantage: float = Field(3.0)

    @model_validator(mode="after")
    def _ranges(self) -> WellbeingParams:
        if self.user_delay_min > self.user_delay_max:
            raise ValueError("user_delay_min must not exceed user_delay_max")
        if self.visit_gap_min > self.visit_gap_max:
            raise ValueError("visit_gap_min must not exceed visit_gap_max")
        return self


def simulate(
    engine: DopamineEngine | None,
    params: WellbeingParams,
    rng: np.random.Generator,
    user: str = "paper",
    config: ModelConfig | None = None,
) -> dict:
    """One run. ``engine=None`` is the oracle (then ``config`` is required)."""
    if user not in USERS:
        raise ValueError(f"unknown user {user!r}")
    cfg = engine.config if engine is not None else config
    dt = cfg.homeostasis.dt
    homeo = Homeostasis(cfg)
    homeo.set_deficits(np.full(cfg.n, params.initial_deficit))
    arbiter = Arbiter(cfg.arbiter)
    if engine is not None:
        engine.reset_episode()
        engine.learning = params.learning
    A = cfg.n
    thr = cfg.homeostasis.activation_threshold
    initial = homeo.wellbeing()
    wb, deficits_log, running_log, dreg_log = [], [], [], []
    pending: np.ndarray | None = None  # stimuli the user is about to show
    bring_at = 0.0
    offered_at = 0.0
    offered = np.zeros(A, dtype=bool)
    running: int | None = None
    zeros = np.zeros(A)
    for i in range(params.steps):
        t = i * dt
        d = homeo.deficits
        if running is None and not offered.any() and pending is None:
            active = d > thr
            if active.any():  # the robot asks for one stimulus
                if engine is None:
                    request = int(np.argmax(np.where(active, d, -np.inf)))
                else:
                    ant = engine.anticipation(d)
                    ok = active & (ant > 0)
                    request = int(np.argmax(np.where(ok, ant, -np.inf))) if ok.any() else \
                        int(np.argmax(np.where(active, d, -np.inf)))
                if user == "paper":
                    pending = np.zeros(A, dtype=bool)
                    bring_at = t + rng.uniform(params.user_delay_min, params.user_delay_max)
                else:  # several: what was asked for and, unasked, each other stimulus
                    pending = rng.random(A) < params.offer_probability
                    bring_at = t + rng.uniform(params.visit_gap_min, params.visit_gap_max)
                pending[request] = True
        if pending is not None and t >= bring_at:
            offered, offered_at, pending = pending, t, None
        perceived = offered.copy()
        cand = candidates(cfg, d, perceived)
        previous = running
        if engine is None:  # the oracle: motivation = the deficit itself
            running = arbiter.decide(d, cand, d, running, None, None, perceived, explore=False)
        else:
            M, _, untried = engine.motivation(d, perceived)
            running = arbiter.decide(M, cand, d, running, rng, untried, perceived)
        step = homeo.step(running)
        ended = np.zeros(A, dtype=bool)
        if previous is not None and previous != running:
            ended[previous] = True  # the robot left it for another action
        finished = running is not None and step.deficits[running] <= 0.0
        if finished:
            ended[running] = True
        # the user takes everything back when the action is over, or gives up
        withdraw = finished or (offered.any() and running is None
                                and t - offered_at >= params.user_patience)
        if withdraw:
            ended |= offered
        if engine is not None:
            tel = engine.step(perceived, step.before, step.reduction, None, None, ended)
            dreg_log.append(tel.dreg.tolist())
        else:
            dreg_log.append(zeros.tolist())
        if finished or (withdraw and running is not None):
            running = None
        if withdraw:
            offered = np.zeros(A, dtype=bool)
        wb.append(homeo.wellbeing())
        deficits_log.append(step.deficits.tolist())
        running_log.append(-1 if running is None else running)
    lo = min(params.mean_from, params.steps - 1)
    return {
        "wellbeing": [float(x) for x in wb],
        "mean_60_300": float(np.mean(wb[lo:])),
        "initial": float(initial),
        "deficits": deficits_log,
        "running": running_log,
        "dreg": dreg_log,
    }


def random_positive(trained: DopamineEngine, rng: np.random.Generator) -> DopamineEngine:
    """A copy of ``trained`` whose gains are uniform in [0, its largest gain]."""
    eng = copy.deepcopy(trained)
    top = float(max(trained.w.max(), 1e-9))
    eng.set_knowledge(rng.uniform(0.0, top, trained.w.shape), trained.delay_mean,
                      trained.delay_count)
    return eng


def baselines(trained: DopamineEngine, params: WellbeingParams,
              rng: np.random.Generator, progress=None, done: int = 0,
              policies=POLICIES, users=USERS) -> dict:
    """Every policy on every user for ``params.seeds`` run seeds (see module docstring).

    Run ``j`` of every policy uses the generator ``default_rng([seed_j, user])`` (the user's
    delays and offers, the arbiter's exploration); the random weights of run ``j`` come
    from ``default_rng([seed_j, 99])``."""
    cfg = trained.config
    seeds = [int(s) for s in rng.integers(0, 2**63 - 1, params.seeds)]
    out: dict = {u: {p: {"means": []} for p in policies} for u in users}
    for seed in seeds:
        for user in users:
            for policy in policies:
                run_rng = np.random.default_rng([seed, USERS.index(user)])
                if policy == "trained":
                    eng = copy.deepcopy(trained)
                elif policy == "untrained":
                    eng = DopamineEngine(cfg)
                elif policy == "random":
                    eng = random_positive(trained, np.random.default_rng([seed, 99]))
                elif policy == "oracle":
                    eng = None
                else:
                    raise ValueError(f"unknown policy {policy!r}")
                res = simulate(eng, params, run_rng, user, config=cfg)
                out[user][policy]["means"].append(res["mean_60_300"])
        done += 1
        if progress is not None:
            progress.update(done)
    for user in users:
        for policy in policies:
            row = out[user][policy]
            m = np.array(row["means"])
            row["mean"] = float(m.mean()) if m.size else float("nan")
            row["std"] = float(m.std()) if m.size else float("nan")
    advantage = {}
    if "trained" in policies and "random" in policies:
        advantage = {u: out[u]["trained"]["mean"] - out[u]["random"]["mean"] for u in users}
    return {"seeds": seeds, "users": out, "advantage": advantage}


def run(
    config: ModelConfig,
    params: WellbeingParams,
    rng: np.random.Generator,
    progress=None,
    engine: DopamineEngine | None = None,
    selection_params=None,
) -> Result:
    if engine is None:
        from minibus.experiments import selection

        engine = DopamineEngine(config)
        sp = selection_params or selection.SelectionParams()
        selection.train(engine, sp, rng, rounds=params.train_rounds, progress=progress)
        done = params.train_rounds
    else:
        done = 0
    trained = copy.deepcopy(engine)
    out = simulate(engine, params, rng)
    metrics = {k: out[k] for k in ("wellbeing", "mean_60_300", "initial")}
    if params.seeds:
        base = baselines(trained, params, rng, progress, done)
        metrics["baselines"] = base
        metrics["pass"] = {
            "paper": bool(base["users"]["paper"]["trained"]["mean"] >= params.paper_min),
            "several": bool(base["advantage"]["several"] >= params.min_advantage),
        }
        out["baselines"] = base
    return Result("wellbeing", metrics, out, engine)
