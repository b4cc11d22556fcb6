"""Well-being regulation (paper §4.6, Fig. 8), with baselines (docs/model.md §8 "wellbeing").

Every run is the runtime's: the real services of ``config/robot.yaml`` lock-stepped in one
process (:func:`minibus.run.inprocess.simulate`, what ``minibus up --sim --in-process``
runs). The experiment only chooses, per run, the model file, the arbiter's policy
(``trained``, ``untrained``, ``random``, ``oracle``), the simulated user (``paper`` or
``several``) and the seed, and reads the run's summary.

Output (metrics): ``wellbeing`` of the Fig. 8 run (trained model, paper's user), its
``initial`` and ``mean_60_300``, ``baselines`` (per user and policy, over ``seeds`` run
seeds) and ``pass`` (``rises``, ``fig8``, ``paper``, ``several``). Runs are independent:
``jobs`` > 1 runs them on local worker processes with the same numbers. The protocol in
full is in :func:`run`'s docstring.
"""

from __future__ import annotations

import copy
import shutil
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, model_validator

from minibus.config.paths import resolve
from minibus.errors import ConfigError
from minibus.experiments.common import Result
from minibus.model import persistence
from minibus.model.config import DEFAULT_CONFIG_PATH, ModelConfig, load_yaml
from minibus.model.dopamine import DopamineEngine

POLICIES = ("trained", "untrained", "random", "oracle")
USERS = ("paper", "several")
SIMUSER = "services.simuser:SimulatedUser"
DOPAMINE = "services.dopamine:DopamineService"
ARBITER = "services.arbiter:ArbiterService"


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
    scenario: str = Field(
        "config/scenarios/cooperative.yaml",
        description="the simulated user both users start from (relative to the repo root)",
    )

    @model_validator(mode="after")
    def _ranges(self) -> WellbeingParams:
        if self.user_delay_min > self.user_delay_max:
            raise ValueError("user_delay_min must not exceed user_delay_max")
        if self.visit_gap_min > self.visit_gap_max:
            raise ValueError("visit_gap_min must not exceed visit_gap_max")
        return self


# -- what a run is made of ------------------------------------------------------------------


def scenario(params: WellbeingParams, user: str) -> dict[str, Any]:
    """The simulated user's scenario for ``user`` (``paper`` or ``several``)."""
    if user not in USERS:
        raise ValueError(f"unknown user {user!r}")
    base = load_yaml(resolve(params.scenario))
    out = dict(base or {}, name=f"wellbeing-{user}", patience=params.user_patience)
    if user == "paper":
        out.update(
            delay_min=params.user_delay_min, delay_max=params.user_delay_max, offer_probability=0.0, take_back="each"
        )
    else:
        out.update(
            delay_min=params.visit_gap_min,
            delay_max=params.visit_gap_max,
            offer_probability=params.offer_probability,
            take_back="all",
        )
    return out


def _service(raw: dict, cls: str) -> dict:
    for spec in raw.get("services") or []:
        if isinstance(spec, dict) and spec.get("class") == cls and spec.get("enabled", True):
            return spec
    raise ConfigError(f"wellbeing: the robot config runs no {cls} service")


def robot_config(
    config: ModelConfig,
    params: WellbeingParams,
    scenario_path: str | Path,
    policy: str = "trained",
    robot: Mapping | None = None,
) -> dict:
    """The robot config of one run: ``robot`` (default ``config/robot.yaml``) with the
    model sections of ``config``, every deficit at ``initial_deficit``, the simulated user
    of ``scenario_path``, online learning as ``learning`` says and, for the oracle, the
    arbiter's ``largest_deficit`` policy."""
    if policy not in POLICIES:
        raise ValueError(f"unknown policy {policy!r}")
    raw = copy.deepcopy(dict(robot) if robot is not None else load_yaml(DEFAULT_CONFIG_PATH))
    robot_processes = {p.get("name"): p for p in raw.get("processes") or [] if isinstance(p, dict)}
    raw.update(config.model_dump(mode="json", by_alias=True))
    # the model's processes keep the robot's runtime keys (the sensor binding, the ask)
    raw["processes"] = [
        {**{k: v for k, v in robot_processes.get(p["name"], {}).items() if k not in p}, **p} for p in raw["processes"]
    ]
    raw["homeostasis"]["initial_deficit"] = params.initial_deficit
    for cls, update in (
        (SIMUSER, {"scenario": str(scenario_path)}),
        (DOPAMINE, {"learning": params.learning}),
        (ARBITER, {"policy": "largest_deficit" if policy == "oracle" else "motivation"}),
    ):
        spec = _service(raw, cls)
        spec["params"] = {**(spec.get("params") or {}), **update}
    return raw


def random_positive(trained: DopamineEngine, rng: np.random.Generator) -> DopamineEngine:
    """A copy of ``trained`` whose gains are uniform in [0, its largest gain]."""
    eng = copy.deepcopy(trained)
    top = float(max(trained.w.max(), 1e-9))
    eng.set_knowledge(rng.uniform(0.0, top, trained.w.shape), trained.delay_mean, trained.delay_count)
    return eng


def run_robot(raw: dict, model: str | None, seed: int, steps: int) -> dict:
    """One run of the whole robot in this process: its summary (:mod:`minibus.observe.summary`)."""
    from minibus.run.inprocess import simulate

    return simulate(steps, seed=seed, config=raw, model=model)


def _mean(summary: dict, params: WellbeingParams) -> float:
    wb = summary["wellbeing"]
    return float(np.mean(wb[min(params.mean_from, len(wb) - 1) :]))


def _run_all(jobs: list[tuple[dict, str | None, int, int]], n_jobs: int, progress, done: int) -> list[dict]:
    """Every run of ``jobs``, in order, one by one or on ``n_jobs`` worker processes."""
    if n_jobs <= 1 or len(jobs) <= 1:
        out = []
        for job in jobs:
            out.append(run_robot(*job))
            done += 1
            if progress is not None:
                progress.update(done)
        return out
    from joblib import Parallel, delayed

    out = []
    par = Parallel(n_jobs=min(n_jobs, len(jobs)), return_as="generator")
    for summary in par(delayed(run_robot)(*job) for job in jobs):
        out.append(summary)
        done += 1
        if progress is not None:
            progress.update(done)
    return out


class _Workspace:
    """Model and scenario files of an experiment run, in a temporary directory."""

    def __init__(self, config: ModelConfig, params: WellbeingParams, robot: Mapping | None) -> None:
        self.dir = Path(tempfile.mkdtemp(prefix="minibus-wellbeing-"))
        self.config, self.params, self.robot = config, params, robot
        self.raws: dict[tuple[str, str], dict] = {}
        from services.simuser.logic import load_scenario

        try:
            for user in USERS:
                path = self.dir / f"{user}.yaml"
                path.write_text(yaml.safe_dump(scenario(params, user), sort_keys=False))
                try:  # a bad one fails here, in one line
                    load_scenario(path, set(config.stimulus_names))
                except ConfigError as exc:
                    raise ConfigError(
                        f"wellbeing.scenario {params.scenario} ({user} user): {str(exc).split(': ', 1)[-1]}"
                    ) from None
                for policy in POLICIES:
                    self.raws[(user, policy)] = robot_config(config, params, path, policy, robot)
        except Exception:
            self.close()
            raise

    def model(self, name: str, engine: DopamineEngine) -> str:
        path = self.dir / f"{name}.npz"
        persistence.save(path, engine)
        return str(path)

    def close(self) -> None:
        shutil.rmtree(self.dir, ignore_errors=True)


def _seeds(rng: np.random.Generator, n: int) -> list[int]:
    return [int(s) for s in rng.integers(0, 2**31, n)]


def baselines(
    trained: DopamineEngine,
    params: WellbeingParams,
    rng: np.random.Generator,
    progress=None,
    done: int = 0,
    policies=POLICIES,
    users=USERS,
    robot: Mapping | None = None,
    jobs: int = 1,
    workspace: _Workspace | None = None,
) -> dict:
    """Every policy with every user for ``params.seeds`` run seeds (see :func:`run`).

    Run ``j`` of every policy and user is the robot run with the seed ``seeds[j]``; the
    random weights of run ``j`` come from ``default_rng([seeds[j], 99])``."""
    cfg = trained.config
    seeds = _seeds(rng, params.seeds)
    ws = workspace or _Workspace(cfg, params, robot)
    try:
        trained_path = ws.model("trained", trained)
        untrained_path = ws.model("untrained", DopamineEngine(cfg))
        jobs_list, keys = [], []
        for j, seed in enumerate(seeds):
            random_path = None
            if "random" in policies:
                random_path = ws.model(f"random-{j}", random_positive(trained, np.random.default_rng([seed, 99])))
            models = {"trained": trained_path, "untrained": untrained_path, "random": random_path, "oracle": None}
            for user in users:
                for policy in policies:
                    if policy not in models:
                        raise ValueError(f"unknown policy {policy!r}")
                    jobs_list.append((ws.raws[(user, policy)], models[policy], seed, params.steps))
                    keys.append((user, policy))
        summaries = _run_all(jobs_list, jobs, progress, done)
    finally:
        if workspace is None:
            ws.close()
    out: dict = {u: {p: {"means": []} for p in policies} for u in users}
    for (user, policy), summary in zip(keys, summaries):
        out[user][policy]["means"].append(_mean(summary, params))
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


def conditions(metrics: dict, params: WellbeingParams) -> dict[str, bool]:
    """The pass conditions of ``metrics`` (see :func:`run`)."""
    out = {
        "rises": bool(metrics["mean_60_300"] > metrics["initial"]),
        "fig8": bool(metrics["mean_60_300"] >= params.paper_min),
    }
    base = metrics.get("baselines")
    if base is not None:
        users = base["users"]
        if "paper" in users and "trained" in users["paper"]:
            out["paper"] = bool(users["paper"]["trained"]["mean"] >= params.paper_min)
        if "several" in base["advantage"]:
            out["several"] = bool(base["advantage"]["several"] >= params.min_advantage)
    return out


def total_runs(params: WellbeingParams) -> int:
    """Robot runs of an experiment run: the Fig. 8 run and every baseline run."""
    return 1 + params.seeds * len(USERS) * len(POLICIES)


def run(
    config: ModelConfig,
    params: WellbeingParams,
    rng: np.random.Generator,
    progress=None,
    engine: DopamineEngine | None = None,
    selection_params=None,
    robot: Mapping | None = None,
    jobs: int = 1,
) -> Result:
    """Train (unless ``engine`` is given), run Fig. 8 and the baselines through the runtime.

    ``robot``: the robot config the runs start from (default ``config/robot.yaml``); its
    model sections are replaced by ``config``'s. ``jobs``: worker processes for the runs.

    Every run is the runtime's: the real services of ``config/robot.yaml`` (sensors,
    perception, homeostasis, dopamine, arbiter, actions, the simulated user, ...) lock-stepped
    in one process on one Zenoh session (:func:`minibus.run.inprocess.simulate`, what
    ``minibus up --sim --in-process`` runs), for ``steps`` steps from every deficit at
    ``initial_deficit``. The experiment only chooses, per run, the robot's model file, the
    arbiter's policy, the simulated user's scenario and the seed, and reads the run's
    summary: its numbers and figure are those of the runtime.

    Two simulated users (:mod:`services.simuser`), both the runtime's default scenario
    (``config/scenarios/cooperative.yaml``: friendly, caresses Mini while it plays) with:

    ``paper``   the paper's experimenter (Fig. 8): brings the stimulus Mini asks for
                (``ask_for_<stimulus>``) after U(user_delay_min, user_delay_max) s, takes it
                away when its action is over, or after ``user_patience`` s if Mini never takes it.
    ``several`` the variant where the decision matters: comes U(visit_gap_min,
                visit_gap_max) s after Mini asks, bringing what was asked for and, unasked,
                each other stimulus with ``offer_probability`` (one object on the RFID reader:
                broccoli and water never together), and takes everything away once an action
                has finished (scenario ``take_back: all``; ``config/scenarios/several.yaml``).

    Policies compared on the same run seeds (``seeds`` runs, seeds drawn from the
    experiment's generator) and the same protocol, each a model file and an arbiter policy:
    ``trained`` (the selection protocol's model, or ``--model``), ``untrained`` (every gain
    0), ``random`` (the trained model's delay statistics with every gain drawn uniform in
    [0, the trained model's largest gain], seeded per run seed), and ``oracle`` (arbiter
    ``policy: largest_deficit``: asks for, and takes, the largest active deficit; no model).
    The dopamine service keeps learning online when ``learning`` is on.

    Metrics: ``wellbeing`` (the Fig. 8 run: the trained model with the paper's user and the
    seed ``run_seed``, one value per step as the homeostasis service published it),
    ``initial`` (its first step's), ``mean_60_300`` (its mean over steps [mean_from, steps)),
    ``baselines``: ``{"seeds": [...], "users": {user: {policy: {"means": [...], "mean",
    "std"}}}, "advantage": {user: trained - random}}``, and ``pass``: ``rises`` (the run's
    mean is above its initial well-being), ``fig8`` (the run's mean >= ``paper_min``) and,
    with baselines, ``paper`` (the trained mean over the seeds with the paper's user >=
    ``paper_min``) and ``several`` (trained - random with the several user >= ``min_advantage``).

    Runs are independent: ``jobs`` > 1 runs them on that many local worker processes
    (joblib/loky), with the same numbers as one by one.
    """
    ws = _Workspace(config, params, robot)  # the users' scenarios are checked before training
    try:
        if engine is None:
            from minibus.experiments import selection

            engine = DopamineEngine(config)
            sp = selection_params or selection.SelectionParams()
            selection.train(engine, sp, rng, rounds=params.train_rounds, progress=progress)
            done = params.train_rounds
        else:
            done = 0
        trained = copy.deepcopy(engine)
        run_seed = _seeds(rng, 1)[0]
        main = _run_all(
            [(ws.raws[("paper", "trained")], ws.model("fig8", trained), run_seed, params.steps)], 1, progress, done
        )[0]
        metrics: dict[str, Any] = {
            "run_seed": run_seed,
            "wellbeing": [float(x) for x in main["wellbeing"]],
            "initial": float(main["wellbeing"][0]),
            "mean_60_300": _mean(main, params),
        }
        if params.seeds:
            metrics["baselines"] = baselines(
                trained, params, rng, progress, done + 1, robot=robot, jobs=jobs, workspace=ws
            )
    finally:
        ws.close()
    metrics["conditions"] = conditions(metrics, params)
    metrics["pass"] = all(metrics["conditions"].values())
    series = {"deficits": main["deficits"], "running": main["running"], "actions": main["actions"]}
    return Result("wellbeing", metrics, series, engine)
