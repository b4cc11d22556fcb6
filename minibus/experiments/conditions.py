"""Pass conditions of a sweep and the heatmaps of their pass fractions.

A :class:`Condition` is a boolean metric (``converged``) or a comparison of a metric with
a number (``mean_60_300>=88``, :func:`parse_condition`; a malformed one is a
:class:`~minibus.errors.UserError`). :func:`pass_fractions` pools a sweep's rows over the
first two grid axes and gives the fraction passing per cell; :func:`draw_heatmap` draws it
into a PNG.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from minibus.errors import UserError
from minibus.model.config import parse_override

if TYPE_CHECKING:
    from minibus.experiments.sweep import Axis


OPS = {">=": "ge", "<=": "le", "==": "eq", "!=": "ne", ">": "gt", "<": "lt"}


@dataclass(frozen=True)
class Condition:
    """``metric`` is true (a boolean metric), or ``metric OP value``."""

    metric: str
    op: str | None = None
    value: Any = None

    @property
    def text(self) -> str:
        return self.metric if self.op is None else f"{self.metric}{self.op}{self.value}"

    @property
    def slug(self) -> str:
        s = self.metric if self.op is None else f"{self.metric}_{OPS[self.op]}_{self.value}"
        return re.sub(r"[^A-Za-z0-9._-]+", "_", str(s))

    def holds(self, v: Any) -> bool | None:
        """Whether a run passes; None when the run has no such metric or it is not
        comparable (NaN, a string against a number)."""
        if v is None:
            return None
        if self.op is None:
            return v if isinstance(v, bool) else None
        if self.op in ("==", "!="):
            return (v == self.value) == (self.op == "==")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v):
            return None
        return {">=": v >= self.value, "<=": v <= self.value, ">": v > self.value, "<": v < self.value}[self.op]


def parse_condition(text: str) -> Condition:
    m = re.fullmatch(r"\s*([^<>=!\s]+)\s*(>=|<=|==|!=|>|<)\s*(\S.*?)\s*", text)
    if not m:
        raise UserError(
            f"bad --pass {text!r}: expected METRIC OP VALUE, OP one of {' '.join(OPS)} (e.g. mean_60_300>=88)"
        )
    metric, op, raw = m.groups()
    value = parse_override(f"x.y={raw}").value
    if op not in ("==", "!=") and (isinstance(value, bool) or not isinstance(value, (int, float))):
        raise UserError(f"bad --pass {text!r}: {op} needs a number")
    return Condition(metric, op, value)


def default_conditions(rows: Iterable[dict[str, Any]], columns: Iterable[str]) -> list[Condition]:
    """Every boolean metric of the rows (grid and bookkeeping columns excluded)."""
    skip = set(columns)
    names: dict[str, None] = {}
    for row in rows:
        names.update(dict.fromkeys(k for k, v in row.items() if isinstance(v, bool) and k not in skip))
    return [Condition(n) for n in names]


def _canon(v: Any) -> str:
    return json.dumps(v, sort_keys=True)


def pass_fractions(rows: Sequence[dict[str, Any]], axes: Sequence[Axis], cond: Condition):
    """Fraction of runs passing per cell of the first two axes (missing axes: one cell).

    Returns ``(xs, ys, fraction, count)``: the x values (first axis), the y values (second
    axis), and arrays of shape (len(ys), len(xs)): the fraction of the cell's runs that
    pass and the number of runs counted (runs without the metric are not counted; an
    empty cell is NaN).
    """
    xs = list(axes[0].values) if len(axes) > 0 else [""]
    ys = list(axes[1].values) if len(axes) > 1 else [""]
    xi = {_canon(v): i for i, v in enumerate(xs)}
    yi = {_canon(v): i for i, v in enumerate(ys)}
    passed = np.zeros((len(ys), len(xs)))
    count = np.zeros((len(ys), len(xs)), dtype=int)
    for row in rows:
        x = xi.get(_canon(row.get(axes[0].key))) if len(axes) > 0 else 0
        y = yi.get(_canon(row.get(axes[1].key))) if len(axes) > 1 else 0
        ok = cond.holds(row.get(cond.metric))
        if x is None or y is None or ok is None:
            continue
        count[y, x] += 1
        passed[y, x] += ok
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(count > 0, passed / np.maximum(count, 1), np.nan)
    return xs, ys, frac, count


def draw_heatmap(
    path: Path, name: str, axes: Sequence[Axis], cond: Condition, rows: Sequence[dict[str, Any]], n_seeds: int
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xs, ys, frac, count = pass_fractions(rows, axes, cond)
    fig, ax = plt.subplots(figsize=(1.6 + 1.2 * len(xs), 1.6 + 0.9 * len(ys)))
    im = ax.imshow(np.ma.masked_invalid(frac), cmap="viridis", vmin=0.0, vmax=1.0, origin="lower", aspect="auto")
    for (r, c), f in np.ndenumerate(frac):
        text = "–" if np.isnan(f) else f"{f:.2f}\n({count[r, c]})"
        ax.text(
            c,
            r,
            text,
            ha="center",
            va="center",
            fontsize=8,
            color="black" if (not np.isnan(f) and f > 0.6) else "white",
        )
    ax.set_xticks(range(len(xs)), [str(v) for v in xs])
    ax.set_yticks(range(len(ys)), [str(v) for v in ys])
    ax.set_xlabel(axes[0].key if axes else "")
    ax.set_ylabel(axes[1].key if len(axes) > 1 else "")
    pooled = f", pooled over {', '.join(a.key for a in axes[2:])}" if len(axes) > 2 else ""
    ax.set_title(
        f"{name}: fraction of runs with {cond.text}\n({n_seeds} seeds a cell{pooled}; runs counted in brackets)",
        fontsize=9,
    )
    fig.colorbar(im, ax=ax, fraction=0.05)
    fig.tight_layout()
    tmp = path.with_name(path.name + ".tmp.png")
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    os.replace(tmp, path)
