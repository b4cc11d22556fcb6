"""``minibus experiment NAME``: reproduce one of the paper's experiments (or all).

Writes ``OUT/NAME/NAME.png`` and ``OUT/NAME/metrics.json``; see
:mod:`minibus.experiments.runner`.
"""

from __future__ import annotations

import argparse
import sys

from minibus.cli.common import seed_arg
from minibus.experiments.runner import NAMES, run_experiment


def register(sub) -> None:
    p = sub.add_parser(
        "experiment",
        help="reproduce the paper's experiments (figures and metrics)",
        description="Reproduce the paper's experiments (Figures 4-8) and the habituation and "
        "adaptation it claims: "
        f"NAME is one of {', '.join(NAMES)} or all.",
    )
    p.add_argument("name", metavar="NAME", help=f"{', '.join(NAMES)} or all")
    p.add_argument("--out", default="results", metavar="DIR", help="output directory (default ./results)")
    p.add_argument(
        "--seed",
        type=seed_arg,
        default=None,
        metavar="N",
        help="random seed (default: seed of config/experiments.yaml)",
    )
    p.add_argument("--config", default=None, metavar="PATH", help="robot config (default config/robot.yaml)")
    p.add_argument(
        "--experiments-config",
        default=None,
        metavar="PATH",
        help="experiment protocols (default config/experiments.yaml)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        dest="overrides",
        help="override a parameter of either file (repeatable); "
        "users.default_beta is the robot's, any other users.KEY the experiment's",
    )
    p.add_argument("--model", default=None, metavar="PATH", help="trained .npz for wellbeing (default: train first)")
    p.add_argument(
        "--jobs",
        type=_jobs,
        default=None,
        metavar="N",
        help="worker processes for the experiments that run the whole robot (wellbeing; default: every local core)",
    )
    p.set_defaults(func=run)


def _jobs(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"--jobs must be a positive integer, got {text!r}")
    return n


def _cores() -> int:
    import os

    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _summary(name: str, m: dict) -> str:
    if name == "anticipation":
        parts = [
            f"round {r}: stimulus {v['stimulus_peak']:.2f} reward {v['reward_peak']:.2f}"
            for r, v in m["rounds"].items()
        ]
        return "; ".join(parts) + f"; v rises: {m['expected_reward_rises']}; pass: {m['pass']}"
    if name == "timing":
        return (
            "; ".join(
                f"{c}: dip {m[c]['dip']:.2f}, burst {m[c]['burst']:.2f}, passes {m[c]['passes']}"
                for c in ("early", "on_time", "late")
            )
            + f"; unexpected burst {m['unexpected_burst']:.2f}; pass: {m['pass']}"
        )
    if name == "users":
        return (
            "; ".join(
                f"{u}: onset {m[u]['onset_dopamine']:+.2f}, engages {m[u]['engages']}"
                for u in ("friendly", "unfriendly")
            )
            + f"; pass: {m['pass']}"
        )
    if name == "selection":
        return f"{m['correct']}/{m['total']} situations correct; pass: {m['pass']}"
    if name == "wellbeing":
        line = f"initial {m['initial']:.1f}, mean over steps 60-300 {m['mean_60_300']:.2f}"
        if "baselines" in m:
            for user, rows in m["baselines"]["users"].items():
                line += f"; {user}: " + ", ".join(f"{p} {r['mean']:.1f}" for p, r in rows.items())
        return line + f"; conditions: {m['conditions']}; pass: {m['pass']}"
    if name == "habituation":
        return (
            "; ".join(
                f"{c}: ratio {m[c]['ratio']:.2f} (expected {m['expected'][c]:g})"
                for c in ("congruent", "inconsistent", "control")
            )
            + f"; pass: {m['pass']}"
        )
    if name == "adaptation":
        e, r = m["extinction"], m["recovery"]

        def after(n, unit=""):
            return "never" if n is None else f"after {n}{unit}"

        return (
            f"{m['action']} stops paying: motivation below the alternatives "
            f"{after(e['rounds_to_motivation'], ' rounds')}, choice changes "
            f"{after(e['rounds_to_choice'])}; effect back: above again "
            f"{after(r['rounds_to_motivation'])}, chosen again {after(r['rounds_to_choice'])}; "
            f"pass: {m['pass']}"
        )
    return ""


def run(args: argparse.Namespace) -> int:
    from minibus.config.spec import check_robot_file

    check_robot_file(args.config)  # the whole robot, cross-references included
    results = run_experiment(
        args.name,
        out_dir=args.out,
        seed=args.seed,
        config_path=args.config,
        experiments_path=args.experiments_config,
        overrides=args.overrides,
        model_path=args.model,
        jobs=args.jobs or _cores(),
    )
    failed = []
    for name, metrics in results.items():
        print(f"{name}: {_summary(name, metrics)} -> {args.out}/{name}/")
        if metrics.get("pass") is False:
            failed.append(name)
    if failed:  # like a test: a reproduction that does not hold is not a success
        print(
            f"minibus: {', '.join(failed)}: the pass conditions do not hold (metrics.json says which)", file=sys.stderr
        )
        return 1
    return 0
