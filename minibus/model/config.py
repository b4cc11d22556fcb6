"""The model's configuration: loading, overrides and validation.

Input: ``config/robot.yaml`` (or another file) and overrides ``SECTION.KEY=VALUE`` (the
value parsed as a YAML scalar; inside ``processes`` the second part names a process or
its index: ``processes.feeding.rate=-0.7``). This module owns the model sections and
ignores every other top-level key: ``processes`` (:class:`ProcessSpec`, one stimulus,
action and deficit each, docs/model.md §1), ``homeostasis`` (:class:`HomeostasisParams`),
``dopamine`` (:class:`DopamineParams`, §3-6), ``arbiter`` (:class:`ArbiterParams`, §7)
and ``users`` (:class:`UsersParams`).

Output: a :class:`ModelConfig` (:func:`load_model_config`,
:meth:`ModelConfig.from_mapping`); :func:`apply_overrides` returns a new dict and
:func:`split_overrides` separates this module's overrides from others'. Failure: an
unknown key inside these sections, or an invalid value, is a
:class:`~minibus.errors.ConfigError` naming the key.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from minibus.config.paths import REPO_ROOT, config_file  # noqa: F401 - REPO_ROOT re-exported
from minibus.errors import ConfigError, format_validation_error  # noqa: F401 - re-exported

# config/ of the working directory if it has one, else of the source tree (minibus.config.paths)
DEFAULT_CONFIG_PATH = config_file("robot.yaml")
DEFAULT_EXPERIMENTS_PATH = config_file("experiments.yaml")

MODEL_SECTIONS = ("processes", "homeostasis", "dopamine", "arbiter", "users")
#: keys of a process entry the runtime owns (how its stimulus is perceived, what Mini says
#: asking for it, how its action is expressed: minibus.config.spec); the model ignores them
RUNTIME_PROCESS_KEYS = ("sensor", "ask", "expression")


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)


class ProcessSpec(_Strict):
    """One internal process (docs/model.md §1, paper Table 3)."""

    name: str = Field(min_length=1)
    deficit: str = Field(min_length=1, description="name of the deficit, e.g. hunger")
    ideal: float = Field(ge=0.0, le=100.0, description="ideal value iv (0 or 100)")
    rate: float = Field(allow_inf_nan=False, description="drift of cv per second")
    stimulus: str = Field(min_length=1, description="stimulus that enables the action")
    action: str = Field(min_length=1, description="action that reduces this deficit")
    effect: float = Field(gt=0.0, allow_inf_nan=False, description="deficit reduction per step")


class HomeostasisParams(_Strict):
    dt: float = Field(1.0, gt=0.0, allow_inf_nan=False)
    activation_threshold: float = Field(20.0, ge=0.0, le=100.0)
    initial_deficit: float = Field(50.0, ge=0.0, le=100.0)


class DopamineParams(_Strict):
    dt: float = Field(1.0, gt=0.0, allow_inf_nan=False)
    micro_t: float = Field(20.0, gt=0.0, allow_inf_nan=False)
    horizon: float = Field(600.0, gt=0.0, allow_inf_nan=False)
    tau: float = Field(20.0, gt=0.0, allow_inf_nan=False)
    tau_delta: float = Field(2.0, gt=0.0, allow_inf_nan=False)
    lam: float = Field(0.75, ge=0.0, lt=1.0, alias="lambda")
    alpha_v: float = Field(0.03, gt=0.0, le=1.0)
    s: float = Field(0.1, ge=0.0, allow_inf_nan=False)
    k: float = Field(0.05, ge=0.0, allow_inf_nan=False)
    vmax: float = Field(100.0, gt=0.0, allow_inf_nan=False)
    eta: float = Field(0.995, gt=0.0, le=1.0)
    phi_congruent: float = Field(0.75, gt=0.0, le=1.0)
    phi_inconsistent: float = Field(0.5, gt=0.0, le=1.0)
    memory_window: float = Field(30.0, ge=0.0, allow_inf_nan=False)
    trace_end: Literal["horizon", "reward"] = Field(
        "horizon",
        description="horizon: a trace runs its whole horizon after the onset (a reward does "
        "not end it; a new onset or an unrewarded abandonment does); reward: it ends on the "
        "step its action is over (docs/model.md §3, the literal reading)",
    )
    reward_closes_microstate: bool = Field(
        True,
        description="with trace_end: horizon, the first reward of a trace ends its current "
        "microstate: from the reward on the trace continues with the next microstate, so "
        "a reward that falls inside a microstate is predicted like one on the grid",
    )
    closed_microstate_trace: Literal["whole", "elapsed"] = Field(
        "whole",
        description="with reward_closes_microstate, how the microstate a reward closes "
        "enters the eligibility trace: whole (as a whole microstate, the input it would "
        "have gathered over micro_t) or elapsed (only the steps it lasted: a microstate "
        "closed 1 s after it began learns about 17 times slower, docs/model.md §4)",
    )
    trace_decay: Literal["microstate", "step"] = Field(
        "microstate",
        description="microstate: the eligibility trace keeps lambda per microstate, "
        "lambda**(dt/micro_t) per step (docs/model.md §4); step: lambda per step of dt",
    )

    trace_input: Literal["tau_delta", "unit"] = Field(
        "tau_delta",
        description="weight of the features entering the trace each step: unit (1) or "
        "tau_delta (dt/tau_delta, the 1/τδ of Eq. 7)",
    )

    @model_validator(mode="after")
    def _steps(self) -> DopamineParams:
        if self.micro_t < self.dt:
            raise ValueError("micro_t must be at least dt")
        if self.horizon < self.micro_t:
            raise ValueError("horizon must be at least micro_t")
        if self.tau < self.dt or self.tau_delta < self.dt:
            raise ValueError("tau and tau_delta must be at least dt (explicit Euler stability)")
        return self

    @property
    def lam_step(self) -> float:
        """Eligibility retention per step of ``dt`` (``trace_decay``)."""
        if self.trace_decay == "microstate":
            step: float = self.lam ** (self.dt / self.micro_t)  # lam >= 0: a float
            return step
        return self.lam

    @property
    def trace_gain(self) -> float:
        """Weight of ``x(t−1)`` added to the trace each step (``trace_input``)."""
        return self.dt / self.tau_delta if self.trace_input == "tau_delta" else 1.0

    def closing_topup(self, rel_reward: np.ndarray) -> np.ndarray:
        """Trace input added, at the first reward ``rel_reward`` steps after the onset, to
        the microstate that reward closes (``closed_microstate_trace: whole``): the input
        of the steps that microstate did not last, ``g·Σ_{d≤i<M} λs^i`` with ``d`` the
        steps it lasted and ``M`` those of a whole one. 0 where nothing is closed early."""
        rel = np.asarray(rel_reward, dtype=np.int64)
        if not (
            self.reward_closes_microstate and self.trace_end == "horizon" and self.closed_microstate_trace == "whole"
        ):
            return np.zeros(rel.shape)
        k_before = np.floor((rel - 1) * self.dt / self.micro_t + 1e-9)
        first = np.ceil(k_before * self.micro_t / self.dt - 1e-9).astype(np.int64)
        d = rel - first
        M = int(round(self.micro_t / self.dt))
        lam = self.lam_step
        missing = np.maximum(M - d, 0)
        if lam < 1.0:
            top = self.trace_gain * lam**d * (1.0 - lam**missing) / (1.0 - lam)
        else:
            top = self.trace_gain * missing.astype(float)
        return np.where((rel >= 1) & (d >= 1), top, 0.0)

    @property
    def n_micro(self) -> int:
        """K, the number of microstates of a trace."""
        return int(math.ceil(self.horizon / self.micro_t - 1e-9))


class ArbiterParams(_Strict):
    candidates: Literal["own_deficit", "any_deficit"] = Field(
        "own_deficit",
        description="own_deficit: an action is a candidate when its stimulus is perceived "
        "and its own process's deficit is active (paper §2.3); any_deficit: when its "
        "stimulus is perceived and any deficit is active",
    )
    margin: float = Field(0.5, ge=0.0, allow_inf_nan=False)
    exploration: Literal["epsilon", "softmax"] = "epsilon"
    epsilon: float = Field(0.1, ge=0.0, le=1.0)
    temperature: float = Field(1.0, gt=0.0, allow_inf_nan=False)


class UsersParams(_Strict):
    default_beta: float = Field(1.0, ge=0.0, allow_inf_nan=False)


class ProcessNames:
    """The names of ``self.processes`` in model order (for the model config and for any
    settings that carry the processes)."""

    processes: tuple[ProcessSpec, ...]

    @property
    def n(self) -> int:
        return len(self.processes)

    @property
    def process_names(self) -> list[str]:
        return [p.name for p in self.processes]

    @property
    def deficit_names(self) -> list[str]:
        return [p.deficit for p in self.processes]

    @property
    def stimulus_names(self) -> list[str]:
        return [p.stimulus for p in self.processes]

    @property
    def action_names(self) -> list[str]:
        return [p.action for p in self.processes]


class ModelConfig(ProcessNames, _Strict):
    """The validated model part of the robot's configuration."""

    processes: tuple[ProcessSpec, ...] = Field(min_length=1)
    homeostasis: HomeostasisParams = HomeostasisParams()
    dopamine: DopamineParams = DopamineParams()
    arbiter: ArbiterParams = ArbiterParams()
    users: UsersParams = UsersParams()

    @field_validator("processes")
    @classmethod
    def _unique(cls, procs: tuple[ProcessSpec, ...]) -> tuple[ProcessSpec, ...]:
        for field in ("name", "deficit", "stimulus", "action"):
            names = [getattr(p, field) for p in procs]
            dup = sorted({n for n in names if names.count(n) > 1})
            if dup:
                raise ValueError(f"each process's {field} must be unique, repeated: {', '.join(dup)}")
        if len(procs) > 16:
            raise ValueError("at most 16 processes (65536 situations)")
        return procs

    @model_validator(mode="after")
    def _same_dt(self) -> ModelConfig:
        if abs(self.homeostasis.dt - self.dopamine.dt) > 1e-12:
            raise ValueError("homeostasis.dt and dopamine.dt must be equal")
        return self

    @classmethod
    def from_mapping(cls, raw: Mapping[str, Any], source: str = "config") -> ModelConfig:
        """Validate the model sections of ``raw``; other top-level keys are ignored."""
        if not isinstance(raw, Mapping):
            raise ConfigError(f"{source}: the top level must be a mapping")
        mine = {k: raw[k] for k in MODEL_SECTIONS if k in raw}
        if "processes" not in mine:
            raise ConfigError(f"{source}: missing section 'processes'")
        if isinstance(mine["processes"], list):
            mine["processes"] = [
                {k: v for k, v in p.items() if k not in RUNTIME_PROCESS_KEYS} if isinstance(p, dict) else p
                for p in mine["processes"]
            ]
        try:
            return cls.model_validate(mine)
        except ValidationError as exc:
            raise ConfigError(f"{source}: {format_validation_error(exc, mine)}") from None


# -- YAML and overrides --------------------------------------------------------------------


def load_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML mapping; a missing or malformed file is a :class:`ConfigError`."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read config {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: not a text (UTF-8) YAML file") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{path}: invalid YAML{where}: {problem}") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: the top level must be a mapping")
    return data


@dataclass(frozen=True)
class Override:
    """A parsed ``SECTION.KEY[.SUBKEY]=VALUE``."""

    text: str
    section: str
    keys: tuple[str, ...]
    value: Any


def parse_override(text: str) -> Override:
    if "=" not in text:
        raise ConfigError(f"bad --set {text!r}: expected SECTION.KEY=VALUE")
    path, _, raw_value = text.partition("=")
    parts = tuple(p.strip() for p in path.strip().split("."))
    if len(parts) < 2 or not all(parts):
        raise ConfigError(f"bad --set {text!r}: expected SECTION.KEY=VALUE")
    try:
        value = yaml.safe_load(raw_value) if raw_value.strip() else ""
    except yaml.YAMLError:
        raise ConfigError(f"bad --set {text!r}: the value is not a YAML scalar") from None
    if isinstance(value, (dict,)):
        raise ConfigError(f"bad --set {text!r}: the value must be a scalar or a list")
    return Override(text, parts[0], parts[1:], value)


def split_overrides(
    overrides: Iterable[str | Override], sections: Iterable[str]
) -> tuple[list[Override], list[Override]]:
    """Split overrides into those whose section is in ``sections`` and the others."""
    wanted = set(sections)
    mine: list[Override] = []
    others: list[Override] = []
    for o in overrides:
        ov = o if isinstance(o, Override) else parse_override(o)
        (mine if ov.section in wanted else others).append(ov)
    return mine, others


def apply_overrides(
    raw: Mapping[str, Any],
    overrides: Iterable[str | Override],
    sections: Iterable[str] | None = None,
) -> dict[str, Any]:
    """Return a deep copy of ``raw`` with the overrides applied.

    With ``sections`` given, an override of any other section is a :class:`ConfigError`.
    Keys are not checked here (validation names unknown keys); a path through a list
    selects the element whose ``name`` matches, or an integer index.
    """
    out = copy.deepcopy(dict(raw))
    allowed = set(sections) if sections is not None else None
    for o in overrides:
        ov = o if isinstance(o, Override) else parse_override(o)
        if allowed is not None and ov.section not in allowed:
            raise ConfigError(
                f"bad --set {ov.text!r}: unknown section {ov.section!r} (expected one of {', '.join(sorted(allowed))})"
            )
        node: Any = out.setdefault(ov.section, {})
        if node is None:
            node = out[ov.section] = {}
        keys = list(ov.keys)
        for i, key in enumerate(keys):
            last = i == len(keys) - 1
            if isinstance(node, list):
                idx = _list_index(node, key, ov.text)
                if last:
                    node[idx] = ov.value
                else:
                    node = node[idx]
            elif isinstance(node, dict):
                if last:
                    node[key] = ov.value
                else:
                    child = node.get(key)
                    if child is None:
                        child = node[key] = {}
                    elif not isinstance(child, (dict, list)):
                        raise ConfigError(f"bad --set {ov.text!r}: {key!r} is not a section")
                    node = child
            else:
                raise ConfigError(f"bad --set {ov.text!r}: {key!r} is not a section")
    return out


def _list_index(items: list[Any], key: str, text: str) -> int:
    for i, item in enumerate(items):
        if isinstance(item, dict) and item.get("name") == key:
            return i
    if key.isdigit() and int(key) < len(items):
        return int(key)
    names = [str(item.get("name")) for item in items if isinstance(item, dict)]
    raise ConfigError(f"bad --set {text!r}: no entry {key!r} (entries: {', '.join(names)})")


def load_model_config(path: str | Path | None = None, overrides: Iterable[str | Override] = ()) -> ModelConfig:
    """Load and validate the model part of a robot config, with ``SECTION.KEY=VALUE``
    overrides applied to the model sections (any other section is an error)."""
    path = Path(path) if path is not None else DEFAULT_CONFIG_PATH
    raw = apply_overrides(load_yaml(path), overrides, sections=MODEL_SECTIONS)
    return ModelConfig.from_mapping(raw, source=str(path))
