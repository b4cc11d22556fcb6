"""Parameter sweeps: one experiment over a grid of overrides and a range of seeds.

A sweep is a plan of runs, one per (grid point, seed); a grid point is a set of
``SECTION.KEY=VALUE`` overrides, all validated (:func:`minibus.experiments.runner.load_setup`)
before anything runs, and a run gives the metrics ``minibus experiment NAME --seed S --set
...`` writes, bit for bit. Runs go to an executor (loky worker processes, or a Dask
cluster's ``get_executor()``). Each finished run is appended at once to ``OUT/runs.jsonl``
(its ``run_id``, a hash of experiment, validated configuration and seed; the grid values;
every metric, flattened); a sweep skips the runs already there, so a killed sweep resumes
and a changed configuration reruns. ``OUT/runs.csv`` is the same table, rewritten when a
sweep ends; ``OUT/pass-<condition>.png`` shows the fraction of runs passing each pass
condition (a boolean metric, or ``mean_60_300>=88``) over the first two grid axes.
The API is listed in :func:`sweep`'s docstring.
"""

from __future__ import annotations

import contextlib
import csv
import fcntl
import hashlib
import itertools
import json
import math
import os
import re
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, Executor, Future, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from minibus.errors import ConfigError, UserError
from minibus.experiments import runner
from minibus.experiments.conditions import (  # noqa: F401
    OPS,
    Condition,
    default_conditions,
    draw_heatmap,
    parse_condition,
    pass_fractions,
)
from minibus.experiments.executors import check_scheduler, dask_executor, local_executor, local_jobs  # noqa: F401
from minibus.model.config import parse_override
from minibus.observe.progress import Progress

RESERVED = ("run_id", "experiment", "seed")


# -- the plan ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Axis:
    """One ``--grid KEY=V1,V2,...``: the key and its parsed values (YAML scalars)."""

    key: str
    values: tuple[Any, ...]
    texts: tuple[str, ...]

    def override(self, i: int) -> str:
        return f"{self.key}={self.texts[i]}"


def _split_values(text: str) -> list[str]:
    """Split on commas outside brackets, so a list value (``[1,3]``) stays one value."""
    parts, depth, cur = [], 0, []
    for ch in text:
        if ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        if ch == "," and depth == 0:
            parts.append("".join(cur))
            cur = []
        else:
            cur.append(ch)
    parts.append("".join(cur))
    return [p.strip() for p in parts]


def parse_grid(specs: Iterable[str]) -> list[Axis]:
    """``["SECTION.KEY=V1,V2", ...]`` to axes; a malformed spec is a :class:`UserError`."""
    axes: list[Axis] = []
    for spec in specs:
        key, sep, rest = spec.partition("=")
        key = key.strip()
        if not sep or not rest.strip():
            raise UserError(f"bad --grid {spec!r}: expected SECTION.KEY=V1,V2,...")
        texts = _split_values(rest)
        if any(not t for t in texts):
            raise UserError(f"bad --grid {spec!r}: an empty value")
        try:
            parsed = [parse_override(f"{key}={t}") for t in texts]
        except ConfigError as exc:
            raise UserError(f"bad --grid {spec!r}: {str(exc).partition(': ')[2] or exc}") from None
        key = ".".join((parsed[0].section, *parsed[0].keys))
        values = tuple(ov.value for ov in parsed)
        if any(a.key == key for a in axes):
            raise UserError(f"bad --grid {spec!r}: {key} is already a grid axis")
        canon = [json.dumps(v, sort_keys=True) for v in values]
        dup = sorted({t for t, c in zip(texts, canon) if canon.count(c) > 1})
        if dup:
            raise UserError(f"bad --grid {spec!r}: repeated value {dup[0]}")
        axes.append(Axis(key, values, tuple(texts)))
    return axes


def parse_seeds(text: str) -> list[int]:
    """``"1-20"``, ``"1,2,5"``, ``"1-5,10"`` to a list of distinct seeds >= 0, in order."""
    seeds: list[int] = []
    for part in str(text).split(","):
        part = part.strip()
        m = re.fullmatch(r"(\d+)(?:\s*-\s*(\d+))?", part)
        if not m:
            raise UserError(f"bad --seeds {text!r}: expected seeds >= 0 such as 1-20 or 1,2,5")
        lo, hi = int(m.group(1)), int(m.group(2) or m.group(1))
        if hi < lo:
            raise UserError(f"bad --seeds {text!r}: the range {part} is empty")
        seeds.extend(s for s in range(lo, hi + 1) if s not in seeds)
    return seeds


@dataclass(frozen=True)
class Run:
    experiment: str
    point: tuple[Any, ...]  # the grid values, in axis order
    seed: int
    setup: runner.Setup
    run_id: str

    def label(self, axes: Sequence[Axis]) -> str:
        parts = [f"{a.key}={v}" for a, v in zip(axes, self.point)] + [f"seed {self.seed}"]
        return " ".join(parts)


def _run_id(name: str, setup: runner.Setup, seed: int) -> str:
    ident = {
        "experiment": name,
        "seed": seed,
        "config": setup.config.model_dump(mode="json", by_alias=True),
        "params": {n: p.model_dump(mode="json") for n, p in sorted(setup.params.items())},
    }
    text = json.dumps(ident, sort_keys=True, allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def plan(
    name: str,
    axes: Sequence[Axis],
    seeds: Sequence[int],
    config_path: str | Path | None = None,
    experiments_path: str | Path | None = None,
    overrides: Sequence[str] = (),
) -> list[Run]:
    """Every run of the sweep, grid point by grid point (first axis slowest), seed by seed.

    Every point is validated here; a bad key or value names the ``--grid`` it came from.
    """
    if name not in runner.NAMES:
        raise UserError(f"unknown experiment {name!r} (choose from {', '.join(runner.NAMES)})")
    if not seeds:
        raise UserError("no seeds to run")
    fixed = list(overrides)
    runner.load_setup(config_path, experiments_path, fixed)  # a bad --set fails alone
    set_keys = {".".join((ov.section, *ov.keys)) for ov in map(parse_override, fixed)}
    for axis in axes:
        if axis.key in set_keys:
            raise UserError(f"{axis.key} is both a --set and a --grid key")
        for i in range(len(axis.values)):
            try:
                runner.load_setup(config_path, experiments_path, fixed + [axis.override(i)])
            except UserError as exc:
                raise UserError(f"--grid {axis.override(i)}: {exc}") from None
    runs: list[Run] = []
    seen: dict[str, str] = {}
    for idx in itertools.product(*(range(len(a.values)) for a in axes)):
        point_over = [a.override(i) for a, i in zip(axes, idx)]
        try:
            setup = runner.load_setup(config_path, experiments_path, fixed + point_over)
        except UserError as exc:
            raise UserError(f"--grid point {' '.join(point_over)}: {exc}") from None
        point = tuple(a.values[i] for a, i in zip(axes, idx))
        first = _run_id(name, setup, seeds[0])
        if first in seen:
            raise UserError(f"--grid points {seen[first]} and {' '.join(point_over)} are the same configuration")
        seen[first] = " ".join(point_over)
        for seed in seeds:
            runs.append(Run(name, point, seed, setup, _run_id(name, setup, seed)))
    return runs


# -- one run -------------------------------------------------------------------------------


def flatten(obj: Any, prefix: str = "") -> dict[str, Any]:
    """Nested metrics to one level: ``{"a": {"b": 1}, "c": [2]}`` -> ``{"a.b": 1, "c.0": 2}``.

    numpy scalars become Python scalars; an empty dict or list stays as a value.
    """
    out: dict[str, Any] = {}
    if isinstance(obj, dict) and obj:
        for k, v in obj.items():
            out.update(flatten(v, f"{prefix}.{k}" if prefix else str(k)))
    elif isinstance(obj, (list, tuple)) and obj:
        for i, v in enumerate(obj):
            out.update(flatten(v, f"{prefix}.{i}" if prefix else str(i)))
    else:
        if isinstance(obj, np.generic):
            obj = obj.item()
        elif isinstance(obj, tuple):
            obj = list(obj)
        out[prefix or "value"] = obj
    return out


def run_point(name: str, setup: runner.Setup, seed: int) -> dict[str, Any]:
    """Run one experiment for one seed and return its flattened metrics (in a worker)."""
    return flatten(runner.run_one(name, setup, seed, progress=False).metrics)


def make_row(run: Run, axes: Sequence[Axis], metrics: dict[str, Any]) -> dict[str, Any]:
    row: dict[str, Any] = {"run_id": run.run_id, "experiment": run.experiment}
    row.update({a.key: v for a, v in zip(axes, run.point)})
    row["seed"] = run.seed
    for k, v in metrics.items():
        row[f"metrics.{k}" if k in row else k] = v
    return row


# -- the table -----------------------------------------------------------------------------


class Table:
    """``OUT/runs.jsonl`` (one line per finished run, appended and flushed at once) and its
    CSV view ``OUT/runs.csv``. While open, the JSON lines file is locked: a second sweep
    into the same directory is refused. A last line cut short by a kill is dropped."""

    def __init__(self, out_dir: str | Path):
        self.dir = Path(out_dir)
        self.jsonl = self.dir / "runs.jsonl"
        self.csv = self.dir / "runs.csv"
        self.rows: list[dict[str, Any]] = []
        self._fh = None

    def __enter__(self) -> Table:
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
            fh = open(self.jsonl, "a+", encoding="utf-8")
        except OSError as exc:
            raise UserError(f"cannot write {self.jsonl}: {exc.strerror or exc}") from None
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            raise UserError(f"another sweep is writing {self.jsonl}") from None
        self._fh = fh
        self._load()
        return self

    def _load(self) -> None:
        fh = self._fh
        fh.seek(0)
        text = fh.read()
        keep = text[: text.rfind("\n") + 1]  # a line without its newline was cut short
        for line in keep.splitlines():
            if not line.strip():
                continue
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                raise UserError(f"{self.jsonl}: a line is not JSON; move the file away to start a new table") from None
            if not isinstance(row, dict) or "run_id" not in row:
                raise UserError(f"{self.jsonl}: a line is not a run of a sweep")
            self.rows.append(row)
        if len(keep) != len(text):
            fh.truncate(len(keep.encode("utf-8")))

    @property
    def done(self) -> set[str]:
        return {r["run_id"] for r in self.rows}

    def append(self, row: dict[str, Any]) -> None:
        self._fh.write(json.dumps(row, allow_nan=True) + "\n")
        self._fh.flush()
        self.rows.append(row)

    def write_csv(self, order: Sequence[str] = ()) -> None:
        """Rewrite ``runs.csv`` (atomically): rows of ``order`` (run ids) first, in that
        order, then the others as they are in the JSON lines; columns in order of first
        appearance."""
        rank = {rid: i for i, rid in enumerate(order)}
        rows = sorted(enumerate(self.rows), key=lambda ir: (rank.get(ir[1]["run_id"], len(rank)), ir[0]))
        columns: dict[str, None] = {}
        for _, row in rows:
            columns.update(dict.fromkeys(row))
        tmp = self.csv.with_suffix(".csv.tmp")
        with open(tmp, "w", newline="", encoding="utf-8") as f:
            w = csv.writer(f)
            w.writerow(columns)
            for _, row in rows:
                w.writerow([_cell(row.get(c)) for c in columns])
        os.replace(tmp, self.csv)

    def __exit__(self, *exc) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None


def _cell(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, (list, dict)):
        return json.dumps(v)
    return v


# -- the sweep ---------------------------------------------------------------------------


@dataclass
class Report:
    out_dir: Path
    total: int
    skipped: int
    ran: int
    seconds: float
    first_seconds: float = float("nan")  # until the first run of this call was in the table
    heatmaps: list[Path] = field(default_factory=list)
    conditions: list[Condition] = field(default_factory=list)

    @property
    def runs_per_second(self) -> float:
        return self.ran / self.seconds if self.seconds > 0 else float("nan")


def sweep(
    name: str,
    axes: Sequence[Axis],
    seeds: Sequence[int],
    out_dir: str | Path,
    config_path: str | Path | None = None,
    experiments_path: str | Path | None = None,
    overrides: Sequence[str] = (),
    conditions: Sequence[Condition] | None = None,
    jobs: int | None = None,
    scheduler: str | None = None,
    scheduler_timeout: float = 10.0,
    progress: bool = True,
    heatmaps: bool = True,
    inline: bool = True,
) -> Report:
    """Run every run of the plan not yet in ``OUT/runs.jsonl``; write the CSV and heatmaps.

    Locally on ``jobs`` loky workers (default: every core this process may use; with one
    and ``inline``, the runs run in this process), or on the Dask scheduler at
    ``scheduler``. A run that fails stops the sweep (the runs already
    finished stay in the table); a :class:`UserError` of a run names the run.

    Public API::

        parse_grid(["dopamine.alpha_v=0.01,0.1", ...]) -> list[Axis]
        parse_seeds("1-20") -> list[int]
        parse_condition("mean_60_300>=88") -> Condition
        plan(name, axes, seeds, config_path=None, experiments_path=None, overrides=()) -> list[Run]
        flatten(metrics) -> dict[str, scalar]
        run_point(name, setup, seed) -> dict          # what a worker runs
        Table(out_dir)                                # runs.jsonl / runs.csv, locked while open
        sweep(name, axes, seeds, out_dir, ..., executor=None, jobs=None, scheduler=None) -> Report
        pass_fractions(rows, axes, condition) -> (xs, ys, fraction, count)
    """
    if scheduler is not None:
        check_scheduler(scheduler)
    runs = plan(name, axes, seeds, config_path, experiments_path, overrides)
    ids = {r.run_id for r in runs}
    columns = [*RESERVED, *(a.key for a in axes)]

    def check(row: dict[str, Any]) -> None:
        """A --pass naming no metric of the experiment fails on the first row, not after
        the whole sweep."""
        for cond in conditions or ():
            if cond.metric not in row:
                known = ", ".join(k for k in row if k not in columns)
                raise UserError(f"--pass {cond.text}: {name} has no metric {cond.metric!r} (metrics: {known[:300]})")

    with Table(out_dir) as table:
        done = table.done
        todo = [r for r in runs if r.run_id not in done]
        for row in table.rows:
            if row["run_id"] in ids:
                check(row)
                break
        t0 = time.perf_counter()
        try:
            workers = min(jobs or local_jobs(), len(todo))
            if todo:
                if scheduler is not None:
                    ctx = dask_executor(scheduler, scheduler_timeout)
                elif workers > 1 or not inline:
                    ctx = local_executor(workers)
                else:  # one worker: in this process, no pool to start
                    ctx = contextlib.nullcontext(None)
                with ctx as ex, Progress(len(todo), label="sweep", enabled=None if progress else False) as bar:
                    first = _drive(ex, todo, axes, table, bar, check) - t0
        finally:
            seconds = time.perf_counter() - t0
            table.write_csv([r.run_id for r in runs])
        report = Report(
            Path(out_dir), len(runs), len(runs) - len(todo), len(todo), seconds, first if todo else float("nan")
        )
        mine = [row for row in table.rows if row["run_id"] in ids]
    if conditions is None:
        conditions = default_conditions(mine, columns)
    report.conditions = list(conditions)
    if heatmaps:
        for cond in conditions:
            path = Path(out_dir) / f"pass-{cond.slug}.png"
            draw_heatmap(path, name, axes, cond, mine, len(seeds))
            report.heatmaps.append(path)
    return report


def _drive(
    ex: Executor | None,
    todo: Sequence[Run],
    axes: Sequence[Axis],
    table: Table,
    bar: Progress,
    check: Callable[[dict[str, Any]], None],
) -> float:
    """Run ``todo`` (on ``ex``, or here when it is None), appending each row as it comes;
    ``check`` sees the first row before it is kept. Returns when (``perf_counter``) the
    first row was kept."""
    first = [math.nan]

    def keep(run: Run, get: Callable[[], dict[str, Any]], finished: int) -> None:
        try:
            metrics = get()
        except UserError as exc:
            raise UserError(f"run {run.label(axes)}: {exc}") from None
        row = make_row(run, axes, metrics)
        if finished == 1:
            check(row)
        table.append(row)
        if finished == 1:
            first[0] = time.perf_counter()
        bar.update(finished)

    if ex is None:
        for i, run in enumerate(todo):
            keep(run, lambda run=run: run_point(run.experiment, run.setup, run.seed), i + 1)
        return first[0]
    pending: dict[Future, Run] = {ex.submit(run_point, r.experiment, r.setup, r.seed): r for r in todo}
    finished = 0
    try:
        while pending:
            ready, _ = wait(list(pending), return_when=FIRST_COMPLETED)
            for fut in ready:
                finished += 1
                keep(pending.pop(fut), fut.result, finished)
    finally:
        for fut in pending:
            fut.cancel()
    return first[0]
