"""Benchmark of ``minibus sweep`` (not a test): run ``python benchmarks/sweep.py``.

Runs the same sweep (same experiment, grid, seeds and overrides, so the same runs) side
by side in one process, each into a fresh output directory:

1. one worker (``--jobs 1``: the runs run one after the other in the sweep's process);
2. one loky worker process (the pool path, to see its start-up and transfer cost);
3. two loky worker processes (``--jobs 2``);
4. with ``--dask``, a Dask ``LocalCluster`` of two single-threaded worker processes on
   loopback (no dashboard), through ``--scheduler``.

For each: runs, wall seconds of :func:`minibus.experiments.sweep.sweep` (pool start-up
and the table included, heatmaps excluded), seconds until the first run is in the table
(start-up, imports in the workers, one run), runs/s, the speed-up over case 1, and runs/s
after the first run (start-up left out). Checks
that every case wrote the same rows (same metrics, bit for bit). Prints a Markdown table;
the load average before and after tells how busy the machine was.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from minibus.experiments import sweep as sw  # noqa: E402


def cpu_model() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=5).stdout
    except (OSError, subprocess.SubprocessError):
        return platform.processor() or "?"
    for line in out.splitlines():
        if line.startswith("Model name:"):
            return line.split(":", 1)[1].strip()
    return "?"


def rows_of(out: Path) -> dict:
    rows = [json.loads(x) for x in (out / "runs.jsonl").read_text().splitlines()]
    return {r["run_id"]: r for r in rows}


def steady(rep) -> float:
    """runs/s once the first run is in: without the pool's start-up and first imports."""
    return (rep.ran - 1) / (rep.seconds - rep.first_seconds)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--experiment", default="timing")
    ap.add_argument("--grid", action="append", default=None,
                    help="default: dopamine.alpha_v=0.01,0.03,0.1 and dopamine.lambda=0.5,0.9")
    ap.add_argument("--seeds", default="1-8")
    ap.add_argument("--set", action="append", default=None, dest="overrides",
                    help="default: timing.rounds=30")
    ap.add_argument("--dask", action="store_true", help="also on a Dask LocalCluster")
    ap.add_argument("--json", default=None, metavar="PATH", help="also write the figures here")
    args = ap.parse_args()
    grid = args.grid or ["dopamine.alpha_v=0.01,0.03,0.1", "dopamine.lambda=0.5,0.9"]
    overrides = args.overrides if args.overrides is not None else ["timing.rounds=30"]
    axes = sw.parse_grid(grid)
    seeds = sw.parse_seeds(args.seeds)
    load0 = os.getloadavg()
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        def one(label, **kw):
            out = Path(tmp) / label.replace(" ", "_")
            rep = sw.sweep(args.experiment, axes, seeds, out, overrides=overrides,
                           progress=False, heatmaps=False, **kw)
            results.append((label, rep, rows_of(out)))
            print(f"{label}: {rep.ran} runs in {rep.seconds:.2f} s", file=sys.stderr)

        one("1 worker (in-process)", jobs=1)
        one("1 loky worker", jobs=1, inline=False)
        one("2 loky workers", jobs=2)
        if args.dask:
            from distributed import LocalCluster

            with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                              host="127.0.0.1", dashboard_address=None) as cluster:
                one("2 Dask workers", scheduler=cluster.scheduler_address)
    load1 = os.getloadavg()
    base_rows = results[0][2]
    same = all(rows == base_rows for _, _, rows in results)
    base = results[0][1].runs_per_second
    n = results[0][1].ran
    print(f"\nSweep of `{args.experiment}`: {' x '.join(str(len(a.values)) for a in axes)} "
          f"grid x {len(seeds)} seeds = {n} runs; --set {' '.join(overrides)}")
    print(f"CPU: {cpu_model()}, {len(os.sched_getaffinity(0))} CPUs; Python "
          f"{platform.python_version()}; load average {load0[0]:.1f} before, "
          f"{load1[0]:.1f} after\n")
    print("| case | runs | s | first run s | runs/s | vs 1 worker | runs/s after the first |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for label, rep, _ in results:
        print(f"| {label} | {rep.ran} | {rep.seconds:.2f} | {rep.first_seconds:.2f} | "
              f"{rep.runs_per_second:.2f} | {rep.runs_per_second / base:.2f}x | "
              f"{steady(rep):.2f} |")
    print(f"\nsame rows in every case: {same}")
    if args.json:
        Path(args.json).write_text(json.dumps({
            "runs": n, "load": [load0[0], load1[0]], "same_rows": same,
            "cases": {label: {"seconds": rep.seconds, "runs_per_s": rep.runs_per_second,
                              "first_s": rep.first_seconds, "steady_runs_per_s": steady(rep)}
                      for label, rep, _ in results}}, indent=2))
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
