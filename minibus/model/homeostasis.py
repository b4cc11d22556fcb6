"""Internal processes, deficits and well-being (docs/model.md §1, paper Eq. 1-3).

Pure numpy, no bus. :class:`Homeostasis` holds the current value of every process in the
order of ``config.processes``; process ``i`` is reduced by action ``i``. Each
:meth:`Homeostasis.step` applies, for the process of the running action, its effect
(deficit floored at 0) instead of that process's drift; every other process drifts by
``rate * dt``, clipped to [0, 100]. It returns the deficits before and after and the
reductions Δd the actions achieved. Well-being is ``100 - mean(d)``;
:func:`situation_index` turns the active deficits into a situation (bit ``i`` for process
``i``). The API is listed in :class:`Homeostasis`'s docstring.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from minibus.model.config import ModelConfig


@dataclass(frozen=True)
class HomeostasisStep:
    """What one step did: deficits before and after, and Δd (reduction by actions)."""

    before: np.ndarray
    deficits: np.ndarray
    reduction: np.ndarray


def situation_index(active: np.ndarray) -> int | np.ndarray:
    """Situation of an active mask (n,) or a batch (..., n): bit i for process i."""
    active = np.asarray(active, dtype=bool)
    bits = np.left_shift(1, np.arange(active.shape[-1], dtype=np.int64))
    out = active.astype(np.int64) @ bits
    return int(out) if np.ndim(out) == 0 else out


def situation_mask(index: int, n: int) -> np.ndarray:
    """Inverse of :func:`situation_index`."""
    return ((int(index) >> np.arange(n)) & 1).astype(bool)


class Homeostasis:
    """The robot's internal processes; state is ``values`` (cv, one per process).

    ``config`` is the model config, or any narrowing of it that has its ``processes``,
    ``homeostasis`` params and ``process_names``/``deficit_names``/``action_names``
    (the homeostasis service's settings).

    Public API::

        h = Homeostasis(config)              # every deficit at homeostasis.initial_deficit
        h.deficits -> np.ndarray (n,)        # d_i = |iv_i - cv_i|, 0..100
        h.set_deficits(d)                    # array (n,) or {process or deficit name: value}
        r = h.step(running=None, dt=None, effects=None)
                                             # running: action index, name, or None;
                                             # effects: Δd applied per process (n,) instead
        r.before, r.deficits, r.reduction    # deficits before/after, Δd_i >= 0 from actions
        h.wellbeing() -> float               # 100 - mean(d)
        h.active() -> np.ndarray[bool]       # d_i > activation_threshold
        situation_index(active) -> int       # bit i set when deficit i is active

    ``step`` applies, for the process of the running action, its effect (deficit floored at 0)
    instead of that process's drift for this step; every other process drifts by
    ``rate * dt`` and is clipped to [0, 100].
    """

    def __init__(self, config: ModelConfig):
        self.config = config
        procs = config.processes
        self.names = config.process_names
        self.ideal = np.array([p.ideal for p in procs], dtype=float)
        self.rate = np.array([p.rate for p in procs], dtype=float)
        self.effect = np.array([p.effect for p in procs], dtype=float)
        # which side of the ideal a deficit lies on: the interior of [0, 100]
        self._side = np.where(self.ideal <= 50.0, 1.0, -1.0)
        self.threshold = config.homeostasis.activation_threshold
        self.dt = config.homeostasis.dt
        self.values = np.zeros(len(procs))
        self.set_deficits(np.full(len(procs), config.homeostasis.initial_deficit))

    @property
    def n(self) -> int:
        return len(self.names)

    @property
    def deficits(self) -> np.ndarray:
        d: np.ndarray = np.abs(self.ideal - self.values)
        return d

    def set_deficits(self, deficits: np.ndarray | Mapping[str, float]) -> None:
        if isinstance(deficits, Mapping):
            d = self.deficits.copy()
            deficit_names = self.config.deficit_names
            for name, value in deficits.items():
                if name in self.names:
                    d[self.names.index(name)] = value
                elif name in deficit_names:
                    d[deficit_names.index(name)] = value
                else:
                    raise KeyError(f"unknown process or deficit {name!r}")
        else:
            d = np.asarray(deficits, dtype=float).reshape(self.n)
        d = np.clip(d, 0.0, 100.0)
        self.values = np.clip(self.ideal + self._side * d, 0.0, 100.0)

    def active(self) -> np.ndarray:
        return self.deficits > self.threshold

    def situation(self) -> int:
        return int(situation_index(self.active()))  # one mask: an int already

    def wellbeing(self) -> float:
        return float(100.0 - self.deficits.mean())

    def action_index(self, running: int | str | None) -> int | None:
        if running is None or isinstance(running, (int, np.integer)):
            return None if running is None else int(running)
        return self.config.action_names.index(running)

    def step(
        self,
        running: int | str | None = None,
        dt: float | None = None,
        effects: np.ndarray | None = None,
    ) -> HomeostasisStep:
        """Advance one step.

        ``running`` is the action that runs during the step (index, name or None): its
        configured effect applies to its process. Alternatively ``effects`` gives the
        deficit reduction applied to each process this step (``(n,)``, >= 0; 0 means
        "no action on this process"), e.g. as reported by action services. A process with
        an effect does not drift this step; its deficit is floored at 0."""
        dt = self.dt if dt is None else dt
        before = self.deficits
        applied = np.zeros(self.n)
        a = self.action_index(running)
        if a is not None:
            applied[a] = self.effect[a]
        if effects is not None:
            applied = np.maximum(applied, np.asarray(effects, dtype=float).reshape(self.n))
        self.values = np.clip(self.values + self.rate * dt, 0.0, 100.0)
        acting = applied > 0
        new_d = np.maximum(0.0, before - applied)
        reduction = np.where(acting, before - new_d, 0.0)
        self.values = np.where(acting, np.clip(self.ideal + self._side * new_d, 0.0, 100.0), self.values)
        return HomeostasisStep(before=before, deficits=self.deficits, reduction=reduction)
