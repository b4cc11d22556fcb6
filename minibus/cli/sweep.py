"""``minibus sweep EXPERIMENT``: one experiment over a grid of parameters and seeds.

Runs in parallel on local loky workers (``--jobs N``) or on a Dask distributed cluster
(``--scheduler tcp://HOST:PORT``); writes ``OUT/runs.jsonl``, ``OUT/runs.csv`` and one
``OUT/pass-<condition>.png`` heatmap per pass condition. See
:mod:`minibus.experiments.sweep`.
"""

from __future__ import annotations

import argparse

from minibus.errors import UserError
from minibus.experiments.runner import NAMES


def register(sub) -> None:
    p = sub.add_parser(
        "sweep",
        help="run an experiment over a grid of parameters and seeds, in parallel",
        description="Run EXPERIMENT (one of "
        f"{', '.join(NAMES)}) for every point of the grid and every seed, on the local "
        "cores or a Dask cluster. Runs already in OUT/runs.jsonl are skipped.",
    )
    p.add_argument("name", metavar="EXPERIMENT", help=", ".join(NAMES))
    p.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="SECTION.KEY=V1,V2,...",
        help="a grid axis: any key --set accepts and its values (repeatable; "
        "the first two axes are the heatmaps' x and y)",
    )
    p.add_argument(
        "--seeds",
        default=None,
        metavar="RANGE",
        help="seeds, e.g. 1-20 or 1,2,5 (default: the seed of config/experiments.yaml)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        dest="overrides",
        help="a parameter fixed for every run (repeatable)",
    )
    p.add_argument(
        "--pass",
        action="append",
        default=None,
        metavar="METRIC OP VALUE",
        dest="conditions",
        help="a pass condition such as mean_60_300>=88 (repeatable; default: every boolean metric)",
    )
    p.add_argument("--out", default=None, metavar="DIR", help="output directory (default ./results/sweep-EXPERIMENT)")
    p.add_argument("--jobs", default=None, metavar="N", help="local worker processes (default: one per core)")
    p.add_argument(
        "--scheduler", default=None, metavar="ADDRESS", help="run on the Dask scheduler at ADDRESS (tcp://HOST:PORT)"
    )
    p.add_argument(
        "--scheduler-timeout", default="10", metavar="S", help="seconds to wait for the scheduler (default 10)"
    )
    p.add_argument("--config", default=None, metavar="PATH", help="robot config (default config/robot.yaml)")
    p.add_argument(
        "--experiments-config",
        default=None,
        metavar="PATH",
        help="experiment protocols (default config/experiments.yaml)",
    )
    p.set_defaults(func=run)


def _positive_int(text: str, flag: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise UserError(f"bad {flag} {text!r}: expected a whole number >= 1") from None
    if value < 1:
        raise UserError(f"bad {flag} {text!r}: expected a whole number >= 1")
    return value


def _seconds(text: str, flag: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise UserError(f"bad {flag} {text!r}: expected seconds > 0") from None
    if not value > 0 or value == float("inf"):
        raise UserError(f"bad {flag} {text!r}: expected seconds > 0")
    return value


def run(args: argparse.Namespace) -> int:
    from minibus.experiments import sweep
    from minibus.experiments.runner import load_setup

    if args.name not in NAMES:
        raise UserError(f"unknown experiment {args.name!r} (choose from {', '.join(NAMES)})")
    if args.jobs is not None and args.scheduler is not None:
        raise UserError("--jobs is for local runs; with --scheduler the cluster's workers run")
    jobs = _positive_int(args.jobs, "--jobs") if args.jobs is not None else None
    timeout = _seconds(args.scheduler_timeout, "--scheduler-timeout")
    axes = sweep.parse_grid(args.grid)
    if args.seeds is not None:
        seeds = sweep.parse_seeds(args.seeds)
    else:
        seeds = [load_setup(args.config, args.experiments_config, args.overrides).seed]
    conditions = [sweep.parse_condition(c) for c in args.conditions] if args.conditions is not None else None
    out = args.out or f"results/sweep-{args.name}"
    report = sweep.sweep(
        args.name,
        axes,
        seeds,
        out,
        config_path=args.config,
        experiments_path=args.experiments_config,
        overrides=args.overrides,
        conditions=conditions,
        jobs=jobs,
        scheduler=args.scheduler,
        scheduler_timeout=timeout,
    )
    rate = f", {report.runs_per_second:.2f} runs/s" if report.ran else ""
    runs = "run" if report.ran == 1 else "runs"
    print(
        f"{args.name}: {report.ran} {runs} in {report.seconds:.1f} s{rate} "
        f"({report.skipped} of {report.total} already in the table) -> {out}/runs.csv"
    )
    if report.heatmaps:
        n = len(report.heatmaps)
        names = ", ".join(c.text for c in report.conditions)
        print(f"{n} heatmap{'s' if n != 1 else ''} ({names}) -> {out}/pass-*.png")
    else:
        print("no pass condition: no boolean metric (give --pass METRIC>=VALUE)")
    return 0
