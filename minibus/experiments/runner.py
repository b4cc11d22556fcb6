"""Run the paper's experiments by name and write their figures and metrics.

:func:`run_experiment` loads ``config/robot.yaml`` (the model) and
``config/experiments.yaml`` (the protocols), applies ``SECTION.KEY=VALUE`` overrides to
either file (``dopamine.tau`` is the model's, ``anticipation.rounds`` an experiment's;
``users.default_beta`` is the model's, any other ``users.KEY`` the users experiment's),
seeds one ``numpy.random.Generator`` per experiment from the same seed, runs it, and
writes ``OUT/NAME/NAME.png`` and ``OUT/NAME/metrics.json``. Same seed, same
configuration: same metrics, bit for bit. An unknown name, key or value is a
:class:`minibus.errors.ConfigError`. The API is listed in :func:`run_experiment`'s
docstring.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ValidationError

from minibus.errors import ConfigError, UserError
from minibus.experiments import (
    adaptation,
    anticipation,
    habituation,
    selection,
    timing,
    users,
    wellbeing,
)
from minibus.experiments.common import Result
from minibus.model import persistence
from minibus.model.config import (
    DEFAULT_CONFIG_PATH,
    DEFAULT_EXPERIMENTS_PATH,
    MODEL_SECTIONS,
    ModelConfig,
    apply_overrides,
    format_validation_error,
    load_yaml,
    split_overrides,
)
from minibus.model.config import UsersParams as ModelUsersParams
from minibus.model.dopamine import DopamineEngine
from minibus.observe.progress import Progress

MODULES = {
    "anticipation": (anticipation, anticipation.AnticipationParams),
    "timing": (timing, timing.TimingParams),
    "users": (users, users.UserAdaptationParams),
    "selection": (selection, selection.SelectionParams),
    "wellbeing": (wellbeing, wellbeing.WellbeingParams),
    "habituation": (habituation, habituation.HabituationParams),
    "adaptation": (adaptation, adaptation.AdaptationParams),
}
NAMES = tuple(MODULES)


@dataclass(frozen=True)
class Setup:
    config: ModelConfig
    params: dict[str, BaseModel]
    seed: int
    #: the robot config file's mapping with the model overrides applied (the experiments
    #: that run the whole robot start from it: its services, bus and clock)
    robot: dict | None = field(default=None, compare=False, repr=False)


def load_setup(
    config_path: str | Path | None = None,
    experiments_path: str | Path | None = None,
    overrides: Iterable[str] = (),
) -> Setup:
    config_path = Path(config_path) if config_path else DEFAULT_CONFIG_PATH
    experiments_path = Path(experiments_path) if experiments_path else DEFAULT_EXPERIMENTS_PATH
    mine, rest = split_overrides(overrides, MODEL_SECTIONS)
    # "users" names both a model section (users.default_beta) and an experiment: a key of
    # the model section goes to robot.yaml, any other key to the experiment
    shared = {"users": set(ModelUsersParams.model_fields)}
    moved = [o for o in mine if o.section in shared and o.keys[0] not in shared[o.section]]
    mine = [o for o in mine if o not in moved]
    exp_over, unknown = split_overrides(rest + moved, NAMES)
    if unknown:
        raise ConfigError(
            f"bad --set {unknown[0].text!r}: unknown section {unknown[0].section!r} "
            f"(model: {', '.join(MODEL_SECTIONS)}; experiments: {', '.join(NAMES)})"
        )
    raw = apply_overrides(load_yaml(config_path), mine)
    try:
        config = ModelConfig.from_mapping(raw, source=str(config_path))
    except ConfigError as exc:
        text = str(exc)
        for o in reversed(mine):  # a bad value given on the command line is the command line's
            path = f"{config_path}: {o.section}.{'.'.join(o.keys)}:"
            if text.startswith(path):
                raise ConfigError(f"--set {o.text!r}: {text[len(str(config_path)) + 2 :]}") from None
        raise
    raw_exp = apply_overrides(load_yaml(experiments_path), exp_over)
    extra = sorted(set(raw_exp) - set(NAMES) - {"seed"})
    if extra:
        raise ConfigError(f"{experiments_path}: {extra[0]}: unknown section")
    params: dict[str, BaseModel] = {}
    for name, (_, cls) in MODULES.items():
        section = raw_exp.get(name) or {}
        if not isinstance(section, dict):
            raise ConfigError(f"{experiments_path}: {name}: must be a mapping")
        try:
            params[name] = cls.model_validate(section)
        except ValidationError as exc:
            msg = format_validation_error(exc)
            # a bad value given on the command line is the command line's, not the file's
            given = [o for o in exp_over if o.section == name and msg.startswith(".".join(o.keys) + ":")]
            where = f"--set {given[-1].text!r}" if given else str(experiments_path)
            raise ConfigError(f"{where}: {name}.{msg}") from None
    seed = raw_exp.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise ConfigError(f"{experiments_path}: seed must be a non-negative integer")
    return Setup(config, params, seed, raw)


def _total(name: str, setup: Setup, trained: bool) -> int:
    p: Any = setup.params[name]
    return {
        "anticipation": lambda: p.rounds,
        "timing": lambda: p.rounds,
        "users": lambda: 2 * p.rounds,
        "selection": lambda: p.rounds,
        "wellbeing": lambda: (0 if trained else p.train_rounds) + wellbeing.total_runs(p),
        "habituation": lambda: p.train_rounds,
        "adaptation": lambda: p.train_rounds + p.extinction_rounds + p.recovery_rounds,
    }[name]()


def run_one(
    name: str, setup: Setup, seed: int, progress: bool = True, engine: DopamineEngine | None = None, jobs: int = 1
) -> Result:
    """One experiment; ``jobs`` worker processes for the ones that run whole robots."""
    module, _ = MODULES[name]
    rng = np.random.default_rng(seed)
    total = _total(name, setup, engine is not None)
    with Progress(total, label=name, enabled=None if (progress and total) else False) as bar:
        if name == "wellbeing":
            return module.run(
                setup.config,
                setup.params[name],
                rng,
                bar,
                engine=engine,
                selection_params=setup.params["selection"],
                robot=setup.robot,
                jobs=jobs,
            )
        return module.run(setup.config, setup.params[name], rng, bar)


def metrics_json(metrics: dict) -> str:
    return json.dumps(metrics, indent=2, allow_nan=True) + "\n"


def run_experiment(
    name: str,
    out_dir: str | Path = "results",
    seed: int | None = None,
    config_path: str | Path | None = None,
    experiments_path: str | Path | None = None,
    overrides: Iterable[str] = (),
    model_path: str | Path | None = None,
    progress: bool = True,
    jobs: int = 1,
) -> dict[str, dict]:
    """Runs the experiment.

    Public API::

        NAMES                                          # the experiment names
        load_setup(config_path=None, experiments_path=None, overrides=()) -> Setup
        run_one(name, setup, seed, progress=True, engine=None, jobs=1) -> Result
        run_experiment(name, out_dir="results", seed=None, config_path=None,
                       experiments_path=None, overrides=(), model_path=None,
                       progress=True, jobs=1) -> dict[name, metrics]
    """
    names = NAMES if name == "all" else (name,)
    if name != "all" and name not in MODULES:
        raise UserError(f"unknown experiment {name!r} (choose from {', '.join(NAMES)}, all)")
    setup = load_setup(config_path, experiments_path, list(overrides))
    seed = setup.seed if seed is None else seed
    engine = None
    if model_path is not None:
        if "wellbeing" not in names:
            raise UserError("--model is only used by the wellbeing experiment")
        engine = DopamineEngine(setup.config)
        persistence.load_into(model_path, engine)
    out_dir = Path(out_dir)
    results: dict[str, dict] = {}
    for n in names:
        res = run_one(n, setup, seed, progress, engine if n == "wellbeing" else None, jobs=jobs)
        target = out_dir / n
        try:
            target.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UserError(f"cannot create {target}: {exc.strerror or exc}") from None
        (target / "metrics.json").write_text(metrics_json(res.metrics), encoding="utf-8")
        from minibus.experiments import figures  # matplotlib: only when drawing

        figures.draw(res, target / f"{n}.png", setup.config)
        results[n] = res.metrics
    return results
