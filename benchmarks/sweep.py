"""Benchmark of ``minibus sweep`` (not a test): run ``python benchmarks/sweep.py``.

Runs the same sweep (same experiment, grid, seeds and overrides) side by side, each into a
fresh directory: in the sweep's own process (``--jobs 1``), on one and on two loky worker
processes and, with ``--dask``, on a Dask ``LocalCluster`` of two single-threaded workers.
For each: wall seconds of :func:`minibus.experiments.sweep.sweep` (heatmaps excluded),
seconds to the first run, runs/s (also after the first run), the speed-up over
``--jobs 1``, and CPU seconds a run over every process. Checks that every case wrote the
same rows, bit for bit (exit status 1 otherwise). ``--repeat`` interleaved rounds (the
order rotating), medians; the load average before and after is printed.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
import bus as busbench  # noqa: E402  benchmarks/bus.py: machine info

from minibus.experiments import sweep as sw  # noqa: E402


def cpu_seconds() -> float:
    """CPU time of this process and of its reaped children (loky and Dask workers once
    their pool or cluster is shut down)."""
    total = 0.0
    for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN):
        r = resource.getrusage(who)
        total += r.ru_utime + r.ru_stime
    return total


def rows_of(out: Path) -> dict:
    rows = [json.loads(x) for x in (out / "runs.jsonl").read_text().splitlines()]
    return {r["run_id"]: r for r in rows}


def steady(rep) -> float:
    """runs/s once the first run is in: without the pool's start-up and first imports."""
    return (rep.ran - 1) / (rep.seconds - rep.first_seconds)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--experiment", default="timing")
    ap.add_argument(
        "--grid",
        action="append",
        default=None,
        help="default: dopamine.alpha_v=0.01,0.03,0.1 and dopamine.lambda=0.5,0.9",
    )
    ap.add_argument("--seeds", default="1-8")
    ap.add_argument("--set", action="append", default=None, dest="overrides", help="default: timing.rounds=30")
    ap.add_argument("--repeat", type=int, default=3, help="rounds of every case, interleaved; the table gives medians")
    ap.add_argument("--dask", action="store_true", help="also on a Dask LocalCluster")
    ap.add_argument("--json", default=None, metavar="PATH", help="also write the figures here")
    args = ap.parse_args()
    grid = args.grid or ["dopamine.alpha_v=0.01,0.03,0.1", "dopamine.lambda=0.5,0.9"]
    overrides = args.overrides if args.overrides is not None else ["timing.rounds=30"]
    axes = sw.parse_grid(grid)
    seeds = sw.parse_seeds(args.seeds)
    cases = [
        ("1 worker (in-process)", {"jobs": 1}),
        ("1 loky worker", {"jobs": 1, "inline": False}),
        ("2 loky workers", {"jobs": 2}),
    ]
    if args.dask:
        cases.append(("2 Dask workers", {"dask": 2}))
    load0 = os.getloadavg()
    measured: dict[str, list[dict]] = {label: [] for label, _ in cases}
    rows: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for rnd in range(args.repeat):
            order = cases[rnd % len(cases) :] + cases[: rnd % len(cases)]  # rotate the order
            for label, kw in order:
                out = Path(tmp) / f"{rnd}-{label.replace(' ', '_')}"
                measured[label].append(one_case(args.experiment, axes, seeds, overrides, out, dict(kw)))
                rows[label] = rows_of(out)
                m = measured[label][-1]
                print(f"round {rnd + 1}: {label}: {m['runs']} runs in {m['seconds']:.2f} s", file=sys.stderr)
    load1 = os.getloadavg()
    same = all(r == rows[cases[0][0]] for r in rows.values())
    med = {label: {k: statistics.median(m[k] for m in ms) for k in ms[0]} for label, ms in measured.items()}
    base = med[cases[0][0]]["runs_per_s"]
    n = med[cases[0][0]]["runs"]
    print(
        f"\nSweep of `{args.experiment}`: {' x '.join(str(len(a.values)) for a in axes)} "
        f"grid x {len(seeds)} seeds = {n:.0f} runs; --set {' '.join(overrides)}; "
        f"median of {args.repeat} interleaved rounds"
    )
    print(
        f"CPU: {busbench.machine()['cpu']}, {len(os.sched_getaffinity(0))} CPUs; Python "
        f"{platform.python_version()}; load average {load0[0]:.1f} before, "
        f"{load1[0]:.1f} after\n"
    )
    print("| case | s | first run s | runs/s | vs 1 worker | runs/s after the first | CPU s a run |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for label, m in med.items():
        print(
            f"| {label} | {m['seconds']:.2f} | {m['first_s']:.2f} | {m['runs_per_s']:.2f} | "
            f"{m['runs_per_s'] / base:.2f}x | {m['steady_runs_per_s']:.2f} | "
            f"{m['cpu_s_per_run']:.3f} |"
        )
    print(f"\nsame rows in every case: {same}")
    if args.json:
        Path(args.json).write_text(
            json.dumps(
                {"runs": n, "load": [load0[0], load1[0]], "same_rows": same, "median": med, "rounds": measured},
                indent=2,
            )
        )
    return 0 if same else 1


def one_case(name, axes, seeds, overrides, out: Path, kw: dict) -> dict:
    c0 = cpu_seconds()
    n_dask = kw.pop("dask", 0)
    if n_dask:
        from distributed import LocalCluster

        with LocalCluster(
            n_workers=n_dask, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
        ) as cluster:
            rep = sw.sweep(
                name,
                axes,
                seeds,
                out,
                overrides=overrides,
                progress=False,
                heatmaps=False,
                scheduler=cluster.scheduler_address,
            )
    else:
        rep = sw.sweep(name, axes, seeds, out, overrides=overrides, progress=False, heatmaps=False, **kw)
    cpu = cpu_seconds() - c0  # the workers' CPU too, once they are gone
    return {
        "runs": rep.ran,
        "seconds": rep.seconds,
        "first_s": rep.first_seconds,
        "runs_per_s": rep.runs_per_second,
        "steady_runs_per_s": steady(rep),
        "cpu_s_per_run": cpu / rep.ran,
    }


if __name__ == "__main__":
    sys.exit(main())
