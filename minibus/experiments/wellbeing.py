"""Well-being regulation (paper §4.6, Fig. 8; docs/model.md §8 "wellbeing").

The whole robot loop, one step per second, with the step-at-a-time API the runtime uses:
:class:`~minibus.model.homeostasis.Homeostasis` (all deficits start at
``initial_deficit``), a trained :class:`~minibus.model.dopamine.DopamineEngine` (the
selection protocol's, or a ``.npz`` given with ``--model``) and the
:class:`~minibus.model.arbiter.Arbiter`. A simulated, cooperative user plays the paper's
experimenter: when the robot is idle it requests one stimulus (the action of highest
anticipated motivation, :meth:`DopamineEngine.anticipation`; the action of the largest
active deficit when none is positive), and the user brings it after a uniform delay in
[user_delay_min, user_delay_max] seconds and takes it back when the action is over (or
after ``user_patience`` seconds if the robot does not take it).

Each step: the arbiter decides from the engine's motivations, the homeostasis steps with
the running action, and the engine steps with the perception and the deficit reductions.
An action ends on the step its deficit reaches 0.

Metrics: ``wellbeing`` (one value per step, after the step), ``initial`` (before the first
step), ``mean_60_300`` (mean over steps [mean_from, steps)).
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from minibus.experiments.common import Result
from minibus.model.arbiter import Arbiter
from minibus.model.config import ModelConfig
from minibus.model.dopamine import DopamineEngine
from minibus.model.homeostasis import Homeostasis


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


def simulate(
    engine: DopamineEngine, params: WellbeingParams, rng: np.random.Generator
) -> dict:
    cfg = engine.config
    dt = cfg.homeostasis.dt
    homeo = Homeostasis(cfg)
    homeo.set_deficits(np.full(cfg.n, params.initial_deficit))
    arbiter = Arbiter(cfg.arbiter)
    engine.reset_episode()
    engine.learning = params.learning
    A = engine.A
    thr = cfg.homeostasis.activation_threshold
    initial = homeo.wellbeing()
    wb, deficits_log, running_log, dreg_log = [], [], [], []
    request: int | None = None
    bring_at = 0.0
    offered_at = 0.0
    offered: int | None = None
    running: int | None = None
    for i in range(params.steps):
        t = i * dt
        d = homeo.deficits
        if running is None and offered is None and request is None:
            ant = engine.anticipation(d)
            active = d > thr
            if active.any():
                ok = active & (ant > 0)
                if ok.any():
                    request = int(np.argmax(np.where(ok, ant, -np.inf)))
                else:
                    request = int(np.argmax(np.where(active, d, -np.inf)))
                bring_at = t + rng.uniform(params.user_delay_min, params.user_delay_max)
        if request is not None and offered is None and t >= bring_at:
            offered, offered_at, request = request, t, None
        perceived = np.zeros(A, dtype=bool)
        if offered is not None:
            perceived[offered] = True
        M, cand, untried = engine.motivation(d, perceived)
        running = arbiter.decide(M, cand, d, running, rng, untried, perceived)
        step = homeo.step(running)
        ended = np.zeros(A, dtype=bool)
        if running is not None and step.deficits[running] <= 0.0:
            ended[running] = True
        if offered is not None and running is None and t - offered_at >= params.user_patience:
            ended[offered] = True  # the robot ignored it: the user gives up
        tel = engine.step(perceived, step.before, step.reduction, None, None, ended)
        if ended.any():
            running = None
            offered = None
        wb.append(homeo.wellbeing())
        deficits_log.append(step.deficits.tolist())
        running_log.append(-1 if running is None else running)
        dreg_log.append(tel.dreg.tolist())
    lo = min(params.mean_from, params.steps - 1)
    return {
        "wellbeing": [float(x) for x in wb],
        "mean_60_300": float(np.mean(wb[lo:])),
        "initial": float(initial),
        "deficits": deficits_log,
        "running": running_log,
        "dreg": dreg_log,
    }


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
    out = simulate(engine, params, rng)
    metrics = {k: out[k] for k in ("wellbeing", "mean_60_300", "initial")}
    return Result("wellbeing", metrics, out, engine)
