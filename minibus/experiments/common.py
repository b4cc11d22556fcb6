"""Helpers shared by the experiments: configuration, single trials, metrics, output.

An experiment module exposes ``run(config, params, rng, progress=None) -> Result`` where
``config`` is the validated :class:`~minibus.model.config.ModelConfig`, ``params`` its
validated section of ``config/experiments.yaml`` and ``rng`` a ``numpy.random.Generator``.
``Result`` holds the metrics (JSON-ready, what the tests assert) and the series the figure
is drawn from; :mod:`minibus.experiments.runner` writes ``NAME.png`` and ``metrics.json``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from minibus.model.dopamine import DopamineEngine


@dataclass
class Result:
    name: str
    metrics: dict[str, Any]
    series: dict[str, Any] = field(default_factory=dict)
    engine: DopamineEngine | None = None


@dataclass
class Trace:
    """One trial's time series for one action."""

    t: np.ndarray
    dreg: np.ndarray
    v: np.ndarray
    stimulus_time: float
    reward_time: float


def run_trial(
    engine: DopamineEngine,
    action: int,
    stimulus_time: float,
    reward_time: float,
    duration: float,
    deficits: np.ndarray,
    external: float = 0.0,
    reduce: bool = True,
) -> Trace:
    """One round: the stimulus of ``action`` is perceived from ``stimulus_time`` until the
    reward at ``reward_time``; the reward is one application of the action's effect on
    its (held) deficit, weighted by γ, plus ``external``. Deficits are held constant, as
    in the paper's protocol. The engine's running state is reset first, its knowledge kept.
    """
    engine.reset_episode()
    cfg = engine.config
    dt = cfg.dopamine.dt
    steps = int(round(duration / dt))
    effect = np.array([p.effect for p in cfg.processes])
    deficits = np.asarray(deficits, dtype=float)
    A = engine.A
    t_axis = np.arange(steps) * dt
    dreg = np.empty(steps)
    v = np.empty(steps)
    st_i = int(round(stimulus_time / dt))
    rt_i = int(round(reward_time / dt))
    zeros = np.zeros(A)
    no = np.zeros(A, dtype=bool)
    for i in range(steps):
        perceived = no.copy()
        if st_i <= i <= rt_i:
            perceived[action] = True
        red, ext, ended = zeros, zeros, None
        if i == rt_i:
            red = zeros.copy()
            if reduce:
                red[action] = min(effect[action], deficits[action])
            ext = zeros.copy()
            ext[action] = external
            ended = no.copy()
            ended[action] = True
        tel = engine.step(perceived, deficits, red, ext, None, ended)
        dreg[i] = tel.dreg[action]
        v[i] = tel.v[action]
    return Trace(t_axis, dreg, v, stimulus_time, reward_time)


def window(trace: Trace, start: float, length: float, closed_left: bool = True) -> np.ndarray:
    """δreg over [start, start + length) (or (start, start + length] if not closed_left)."""
    t = trace.t
    if closed_left:
        m = (t >= start) & (t < start + length)
    else:
        m = (t > start) & (t <= start + length)
    return trace.dreg[m]


def process_index(config, name: str) -> int:
    names = config.process_names
    if name not in names:
        from minibus.errors import ConfigError

        raise ConfigError(f"unknown process {name!r} (processes: {', '.join(names)})")
    return names.index(name)


def held_deficits(config, index: int, level: float) -> np.ndarray:
    """Deficits with process ``index`` at ``level`` and every other one at 0 (inactive)."""
    d = np.zeros(config.n)
    d[index] = level
    return d
