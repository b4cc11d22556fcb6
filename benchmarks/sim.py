"""Simulation speed, in one run: in-process vs multi-process `--sim`, fleets, and raw RTT.

    python benchmarks/sim.py [--steps 3000] [--day] [--mp-steps 300] [--mp-runs N] [--fleet 1,10,50] [--baseline DIR]

Measured side by side: raw routed ping-pong p50 (``benchmarks/bus.py``'s raw case);
multi-process ``minibus up --sim --steps S`` (ms a step, step / raw RTT, the CPU a step
from a long run minus a short one, and the shortest step that CPU allows on this
machine's cores); in-process ``--sim --in-process`` (``--steps``, or ``--day`` for 86,400:
steps/s, CPU, peak RSS, and the RSS of a run ten times shorter); fleets
``--robots N`` (the cost of one robot-step). ``--baseline DIR`` runs every case with
another source tree right after this tree's; ``--mp-runs N`` repeats the multi-process
pair. Every command runs ``config/robot.yaml`` on a free loopback port, seed 0, in its own
process group. Exit status 1 when a target is missed (in-process <= 1 ms a step;
multi-process <= 10 raw round trips a step; fleet cost within 2x from N=1 to the largest).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bus as busbench  # noqa: E402  (benchmarks/bus.py)
import model as modelbench  # noqa: E402  (benchmarks/model.py)
import runtime as rtbench  # noqa: E402  (benchmarks/runtime.py)

REPO = Path(__file__).resolve().parents[1]
STEPS_LINE = re.compile(
    r"minibus: (\d+) (?:steps|robots, (\d+) robot-steps) in (\d+\.\d+) s"
    r"(?: \((\d+) us a robot-step after step (\d+)\))?"
)


def run_up(tmp: Path, name: str, *args: str, timeout: float, tree: Path = REPO) -> dict[str, Any]:
    """Run ``minibus up --sim ...`` on a free port; wall, CPU and peak RSS of the command,
    and the seconds of the lock-stepped steps it reports. ``tree``: the source tree to run
    (another commit's, for a before/after in the same run)."""
    cfg, env = rtbench.sim_run_setup(tmp, name, tree)
    err_path = tmp / f"{name}.err"
    t0 = time.perf_counter()
    with open(err_path, "w") as fe:
        proc = subprocess.Popen(
            [sys.executable, "-m", "minibus.cli.main", "up", "--config", str(cfg), "--sim", "--seed", "0", *args],
            cwd=tree,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=fe,
            start_new_session=True,
        )
    deadline = time.monotonic() + timeout
    try:
        while True:
            pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                break
            if time.monotonic() > deadline:
                raise TimeoutError(f"`minibus up {' '.join(args)}` did not finish in {timeout:g} s")
            time.sleep(0.05)
    finally:
        try:
            os.killpg(proc.pid, 9)
        except (ProcessLookupError, PermissionError):
            pass
    proc.returncode = os.waitstatus_to_exitcode(status)
    wall = time.perf_counter() - t0
    text = err_path.read_text()
    if proc.returncode != 0:
        raise RuntimeError(f"`minibus up {' '.join(args)}` exited with {proc.returncode}: {text[-1500:]}")
    m = STEPS_LINE.search(text)
    if m is None:
        raise RuntimeError(f"no 'N steps in X s' line from `minibus up {' '.join(args)}`")
    return {
        "steps": int(m.group(2) or m.group(1)),
        "seconds": float(m.group(3)),
        "wall_s": wall,
        "steady_us": float(m.group(4)) if m.group(4) else None,
        "warm_step": int(m.group(5) or 0),
        "cpu_s": usage.ru_utime + usage.ru_stime,
        "maxrss_mb": usage.ru_maxrss / 1024,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=3000, help="in-process steps (default 3000)")
    p.add_argument("--day", action="store_true", help="in-process: a simulated day, 86,400 steps")
    p.add_argument("--mp-steps", type=int, default=300, help="multi-process steps (default 300)")
    p.add_argument(
        "--mp-runs",
        type=int,
        default=1,
        help="multi-process runs of each tree, interleaved A B A B ... with --baseline, each pair "
        "after a raw ping-pong of its own (default 1); the median run is the one reported",
    )
    p.add_argument("--fleet", default="1,10,50", help="fleet sizes (default 1,10,50)")
    p.add_argument("--fleet-steps", type=int, default=100, help="steps of each fleet run (default 100)")
    p.add_argument("--rounds", type=int, default=2000, help="raw ping-pong round trips (default 2000)")
    p.add_argument(
        "--baseline",
        metavar="DIR",
        default=None,
        type=Path,
        help="also run every case with this source tree (e.g. `git archive a7b92ce | "
        "tar -x -C DIR`), each right after this tree's: before and after in one run",
    )
    p.add_argument("--json", metavar="PATH", default=None)
    args = p.parse_args(argv)
    steps = 86_400 if args.day else args.steps
    fleet = [int(n) for n in args.fleet.split(",") if n.strip()]
    started = time.monotonic()
    out: dict[str, Any] = {"machine": busbench.machine(), "git": rtbench.git_state()}
    with tempfile.TemporaryDirectory(prefix="minibus-simbench-") as tmpdir:
        tmp = Path(tmpdir)
        print("raw routed ping-pong ...", file=sys.stderr, flush=True)
        out["raw"] = raw = rtbench.raw_pingpong(None, args.rounds, 200)
        rtt_ms = raw["p50_ms"]
        print("dopamine engine alone ...", file=sys.stderr, flush=True)
        out["engine_us"] = engine_us = 1e6 * modelbench.engine_steps(modelbench.config_with(4), 3000)
        out["mp_pairs"] = pairs = []
        for i in range(max(1, args.mp_runs)):
            pair: dict[str, Any] = {"raw": raw if i == 0 else rtbench.raw_pingpong(None, args.rounds, 200)}
            print(
                f"multi-process --sim --steps {args.mp_steps} ({i + 1}/{args.mp_runs}) ...", file=sys.stderr, flush=True
            )
            pair["after"] = run_up(tmp, f"multi{i}", "--steps", str(args.mp_steps), timeout=600)
            if args.baseline is not None:
                print(
                    f"baseline multi-process --sim --steps {args.mp_steps} ({args.baseline}) ...",
                    file=sys.stderr,
                    flush=True,
                )
                pair["before"] = run_up(
                    tmp, f"baseline{i}", "--steps", str(args.mp_steps), timeout=600, tree=args.baseline.resolve()
                )
            pairs.append(pair)
        by_time = sorted(pairs, key=lambda pr: pr["after"]["seconds"])
        out["multi"] = multi = by_time[len(by_time) // 2]["after"]
        if args.baseline is not None:
            out["baseline"] = sorted((pr["before"] for pr in pairs), key=lambda r: r["seconds"])[len(pairs) // 2]
        base = args.baseline.resolve() if args.baseline is not None else None
        mp_short = max(1, args.mp_steps // 5)  # the CPU a step: the long runs minus this one (start-up)
        print(f"multi-process --sim --steps {mp_short} (the CPU a step) ...", file=sys.stderr, flush=True)
        out["multi_short"] = run_up(tmp, "multi-short", "--steps", str(mp_short), timeout=600)
        print(f"in-process --sim --steps {steps} ...", file=sys.stderr, flush=True)
        out["single"] = single = run_up(
            tmp, "single", "--in-process", "--steps", str(steps), timeout=max(600, steps * 0.02)
        )
        if base is not None:
            out["baseline_single"] = run_up(
                tmp, "b-single", "--in-process", "--steps", str(steps), timeout=max(600, steps * 0.05), tree=base
            )
        short = max(1, steps // 10)
        out["single_short"] = run_up(tmp, "single-short", "--in-process", "--steps", str(short), timeout=600)
        if base is not None:
            out["baseline_single_short"] = run_up(
                tmp, "b-single-short", "--in-process", "--steps", str(short), timeout=600, tree=base
            )
        out["fleet"], out["baseline_fleet"] = {}, {}
        for n in fleet:
            print(f"fleet of {n} x {args.fleet_steps} steps ...", file=sys.stderr, flush=True)
            out["fleet"][n] = run_up(
                tmp, f"fleet{n}", "--robots", str(n), "--steps", str(args.fleet_steps), timeout=1200
            )
            if base is not None:
                out["baseline_fleet"][n] = run_up(
                    tmp, f"b-fleet{n}", "--robots", str(n), "--steps", str(args.fleet_steps), timeout=1200, tree=base
                )
        rtt2 = rtbench.raw_pingpong(None, args.rounds, 200)  # again at the end: the machine's load drifts
        out["raw_end"] = rtt2
    ms = lambda r: 1000 * r["seconds"] / r["steps"]  # noqa: E731
    info = out["machine"]
    print(
        f"\nmachine: {info['nproc']} cpus, {info['cpu']}, Python {info['python']}, zenoh {info['zenoh']}; "
        f"load average at the end {os.getloadavg()[0]:.1f}; commit {out['git'].get('commit', '?')}"
    )
    print(
        f"raw routed ping-pong p50 {rtt_ms * 1000:.0f} us (at the end: {rtt2['p50_ms'] * 1000:.0f} us); "
        f"the dopamine engine's step alone {engine_us:.0f} us"
    )
    short = out["single_short"]
    cpu_step = 1000 * (single["cpu_s"] - short["cpu_s"]) / max(1, single["steps"] - short["steps"])
    out["single_cpu_ms_per_step"] = cpu_step
    print(
        f"in-process CPU a step (long run minus short run, start-up cancelled out): {cpu_step:.3f} ms "
        f"= {1000 * cpu_step / engine_us:.1f} engine steps"
    )
    if "baseline_single" in out:
        b, bs = out["baseline_single"], out["baseline_single_short"]
        bcpu = 1000 * (b["cpu_s"] - bs["cpu_s"]) / max(1, b["steps"] - bs["steps"])
        out["baseline_single_cpu_ms_per_step"] = bcpu
        print(f"the same, baseline tree: {bcpu:.3f} ms; after/before x{cpu_step / bcpu:.2f}")
    mshort = out["multi_short"]
    mp_cpu = 1000 * (multi["cpu_s"] - mshort["cpu_s"]) / max(1, multi["steps"] - mshort["steps"])
    cores = info["nproc"] or 1
    out["multi_cpu_ms_per_step"], out["multi_cpu_floor_rtt"] = mp_cpu, mp_cpu / cores / rtt_ms
    print(
        f"multi-process CPU a step, every process (the median run minus a {mshort['steps']}-step run): "
        f"{mp_cpu:.2f} ms; on {cores} cores no step is shorter than {mp_cpu / cores:.2f} ms "
        f"= {mp_cpu / cores / rtt_ms:.1f} raw RTT (the target: 10)"
    )
    print()
    print(
        f"{'run':<34}{'steps':>7}{'steps s':>9}{'ms/step':>9}{'steps/s':>9}{'/ raw RTT':>10}"
        f"{'cpu s':>7}{'wall s':>8}{'RSS MB':>8}"
    )
    rows = [("before: multi-process --sim", out["baseline"])] if "baseline" in out else []
    rows += [("multi-process --sim", multi), (f"multi-process --sim ({mshort['steps']} steps)", mshort)]
    if "baseline_single" in out:
        rows += [("before: in-process --sim", out["baseline_single"])]
    rows += [("in-process --sim", single)]
    if "baseline_single_short" in out:
        rows += [("before: in-process (1/10 steps)", out["baseline_single_short"])]
    rows += [("in-process --sim (1/10 steps)", out["single_short"])]
    for label, r in rows:
        print(
            f"{label:<34}{r['steps']:>7}{r['seconds']:>9.2f}{ms(r):>9.3f}{r['steps'] / r['seconds']:>9.0f}"
            f"{ms(r) / rtt_ms:>10.1f}{r['cpu_s']:>7.1f}{r['wall_s']:>8.1f}{r['maxrss_mb']:>8.0f}"
        )
    if len(pairs) > 1 or "before" in pairs[0]:
        print(
            f"\n{'multi-process pair':<20}{'raw RTT us':>11}{'after ms':>10}{'/ RTT':>7}{'before ms':>11}"
            f"{'/ RTT':>7}{'after/before':>14}"
        )
        ratios = []
        for i, pr in enumerate(pairs):
            rtt = pr["raw"]["p50_ms"]
            a = ms(pr["after"])
            line = f"{i + 1:<20}{1000 * rtt:>11.0f}{a:>10.2f}{a / rtt:>7.1f}"
            if "before" in pr:
                b = ms(pr["before"])
                ratios.append(a / b)
                line += f"{b:>11.2f}{b / rtt:>7.1f}{a / b:>14.2f}"
            print(line)
        if ratios:
            import statistics

            out["mp_ratio_median"] = statistics.median(ratios)
            print(
                f"median after/before x{out['mp_ratio_median']:.2f}; median step / raw RTT after "
                f"{statistics.median(ms(pr['after']) / pr['raw']['p50_ms'] for pr in pairs):.1f}, before "
                f"{statistics.median(ms(pr['before']) / pr['raw']['p50_ms'] for pr in pairs):.1f}"
            )
    print(
        f"\n{'fleet':<10}{'robot-steps':>12}{'steps s':>9}{'us/robot-step':>15}{'steady us':>11}"
        f"{'cpu s':>7}{'RSS MB':>8}"
    )
    per = {}
    for n, r in out["fleet"].items():
        whole = 1e6 * r["seconds"] / r["steps"]
        per[n] = r["steady_us"] or whole  # after the first steps (publisher declarations)
        print(
            f"N = {n:<6}{r['steps']:>12}{r['seconds']:>9.2f}{whole:>15.0f}{per[n]:>11.0f}"
            f"{r['cpu_s']:>7.1f}{r['maxrss_mb']:>8.0f}"
        )
        b = out["baseline_fleet"].get(n)
        if b is not None:
            bwhole = 1e6 * b["seconds"] / b["steps"]
            print(
                f"  before  {b['steps']:>12}{b['seconds']:>9.2f}{bwhole:>15.0f}{(b['steady_us'] or bwhole):>11.0f}"
                f"{b['cpu_s']:>7.1f}{b['maxrss_mb']:>8.0f}   after/before x{whole / bwhole:.2f}"
            )
    ok = True
    checks = [
        (f"in-process {ms(single):.3f} ms a step (target <= 1)", ms(single) <= 1.0),
        (f"multi-process step = {ms(multi) / rtt_ms:.1f} raw RTT (target <= 10)", ms(multi) / rtt_ms <= 10),
    ]
    if len(per) > 1:
        spread = max(per.values()) / min(per.values())
        checks.append((f"fleet cost per robot-step max/min x{spread:.2f} (target <= 2)", spread <= 2.0))
    print()
    for text, good in checks:
        ok &= good
        print(f"{text}: {'ok' if good else 'MISSED'}")
    print(f"\ntotal {time.monotonic() - started:.0f} s")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1, default=str))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
