"""Recording benchmark: does a running recorder slow the robot? Side by side, in one run.

    python benchmarks/record.py [--trials 300] [--blocks 4] [--sim-runs 4] [--steps 300] [--json out.json]

1. **Stimulus -> decision latency** of a real-time robot, as ``benchmarks/runtime.py``
   measures it: one robot runs the whole time, trials run in ``--blocks`` alternating
   pairs of blocks, without and then with a ``minibus record`` process attached to the
   robot's router (every key but health, into a temporary MCAP file).
2. **``--sim`` steps per second**: ``minibus up --sim --steps N --seed 0``, ``--sim-runs``
   times each, alternately without and with ``--record OUT.mcap``, from the clock's
   ``clock_finished`` line.

Target: with the recorder, p99 latency and median steps/s within 10 % of without (exit
status 1 when missed). Loopback only, free ports, no scouting.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bus as busbench  # noqa: E402  benchmarks/bus.py: free ports, machine info
import runtime as rt  # noqa: E402  benchmarks/runtime.py: the robot, the trials, the sim runs

from minibus.log import configure  # noqa: E402

TARGET = 0.10


def trials_raw(session, keys, w, n: int, args) -> list[int]:
    """``runtime.latency_trials``' onset latencies (ns), raw rather than summarised."""
    captured: list[list[int]] = []
    summary = rt.summary_ms

    def keep(values):
        captured.append(list(values))
        return summary(values)

    rt.summary_ms = keep
    try:
        result = rt.latency_trials(session, keys, w, n, 0, args.tick, args.trial_timeout, args.gap, args.budget)
    finally:
        rt.summary_ms = summary
    return captured[0] if result["counts"]["measured"] else []


def measure_latency(procs: rt.Procs, tmp: Path, model: Path, args) -> dict[str, Any]:
    off: list[int] = []
    on: list[int] = []
    recorded = []
    with rt.latency_robot(procs, tmp, model, tick=args.tick) as robot:
        session, keys, w, cfg, endpoint = robot.session, robot.keys, robot.watcher, robot.cfg, robot.endpoint
        trials_raw(session, keys, w, args.warmup, args)  # warm-up, not measured
        for block in range(args.blocks):
            off += trials_raw(session, keys, w, args.trials, args)
            out = tmp / f"latency-{block}.mcap"
            rec = procs.start(f"record-{block}", "record", str(out), "--config", str(cfg), "--connect", endpoint)
            t0 = time.monotonic()
            while not out.exists() or out.stat().st_size < 1000:
                if rec.poll() is not None or time.monotonic() - t0 > 30:
                    raise RuntimeError(f"minibus record did not start (see {rec.err_path})")
                time.sleep(0.05)
            time.sleep(2.0)  # its start-up (imports, session) is not what is measured
            on += trials_raw(session, keys, w, args.trials, args)
            rec.send_signal(signal.SIGINT)
            rec.wait(timeout=30)
            recorded.append(out.stat().st_size)
            print(
                f"  block {block + 1}/{args.blocks}: {len(off)} trials without, {len(on)} with a recorder",
                file=sys.stderr,
                flush=True,
            )
    return {"without": rt.summary_ms(off), "with": rt.summary_ms(on), "recorded_bytes": recorded}


def measure_sim(procs: rt.Procs, tmp: Path, args) -> dict[str, list[dict[str, Any]]]:
    runs: dict[str, list[dict[str, Any]]] = {"without": [], "with": []}
    for i in range(args.sim_runs):
        for case in ("without", "with"):
            cfg = rt.write_config(tmp, f"sim-{case}-{i}.yaml", rt.robot_config(busbench.free_port(), latency=False))
            extra = ["--record", str(tmp / f"sim-{i}.mcap")] if case == "with" else []
            proc, wall = procs.run(
                f"sim-{case}-{i}",
                "up",
                "--config",
                str(cfg),
                "--sim",
                "--steps",
                str(args.steps),
                "--seed",
                "0",
                "--log-level",
                "info",
                *extra,
                timeout=300,
            )
            if proc.returncode != 0:
                raise RuntimeError(f"sim run exited with {proc.returncode} (see {proc.err_path})")
            fin = [e for e in rt.json_events(proc.err_path.read_text()) if e.get("event") == "clock_finished"]
            if not fin:
                raise RuntimeError(f"sim run: no clock_finished line (see {proc.err_path})")
            seconds = fin[-1]["seconds"]
            runs[case].append(
                {
                    "seconds": seconds,
                    "steps_per_s": fin[-1]["steps"] / seconds,
                    "wall_s": wall,
                    "bytes": (tmp / f"sim-{i}.mcap").stat().st_size if case == "with" else None,
                }
            )
            print(
                f"  sim {case} recorder {i + 1}/{args.sim_runs}: {fin[-1]['steps'] / seconds:.0f} steps/s",
                file=sys.stderr,
                flush=True,
            )
    return runs


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, default=300, help="measured trials per block (default 300)")
    p.add_argument("--blocks", type=int, default=4, help="pairs of blocks without/with a recorder (default 4)")
    p.add_argument("--warmup", type=int, default=20)
    p.add_argument("--trial-timeout", type=float, default=1.0)
    p.add_argument("--gap", type=float, default=0.005)
    p.add_argument("--budget", type=float, default=120.0, help="s at most per block of trials")
    p.add_argument("--tick", type=float, default=1.0)
    p.add_argument("--train-rounds", type=int, default=300)
    p.add_argument("--sim-runs", type=int, default=4, help="--sim runs without and with a recorder (default 4)")
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--json", default=None, metavar="PATH")
    args = p.parse_args(argv)
    configure("error")
    info = rt.machine_info()
    started = time.monotonic()
    with rt.workspace("minibus-bench-record-", train_rounds=args.train_rounds) as (tmp, procs, model, _):
        print("latency: one robot, blocks without and with a recorder ...", file=sys.stderr, flush=True)
        lat = measure_latency(procs, tmp, model, args)
        print(f"sim: {args.sim_runs} x 2 runs of {args.steps} steps ...", file=sys.stderr, flush=True)
        sim = measure_sim(procs, tmp, args)
    info["loadavg_end"] = " ".join(f"{x:.1f}" for x in os.getloadavg())
    med = {case: statistics.median(r["steps_per_s"] for r in runs) for case, runs in sim.items()}
    p99 = {case: lat[case]["p99_ms"] for case in ("without", "with")}
    sim_ratio = med["with"] / med["without"]
    lat_ratio = p99["with"] / p99["without"] if p99["without"] and p99["with"] else None
    g = info["git"]
    print(
        f"\nmachine: {info['nproc']} cpus, {info['cpu']}, Python {info['python']}, zenoh {info['zenoh']}; "
        f"load average {info['loadavg_start']} at start, {info['loadavg_end']} at end"
    )
    print(f"code: commit {g['commit']}" + (f" + changes in {', '.join(g['modified'])}" if g["modified"] else ""))
    print(f"\n{'stimulus -> decision':<24}{'n':>6}{'p50 ms':>9}{'p90 ms':>9}{'p99 ms':>9}{'max ms':>9}")
    for case in ("without", "with"):
        r = lat[case]
        print(
            f"{case + ' recorder':<24}{r['n']:>6}{rt.fmt(r['p50_ms'], '.3f'):>9}{rt.fmt(r['p90_ms'], '.3f'):>9}"
            f"{rt.fmt(r['p99_ms'], '.3f'):>9}{rt.fmt(r['max_ms'], '.3f'):>9}"
        )
    print(
        f"\n{'--sim ' + str(args.steps) + ' steps':<24}"
        + "".join(f"{'run ' + str(i + 1):>9}" for i in range(args.sim_runs))
        + f"{'median':>9}"
    )
    for case in ("without", "with"):
        print(
            f"{case + ' recorder':<24}"
            + "".join(f"{r['steps_per_s']:>9.0f}" for r in sim[case])
            + f"{med[case]:>9.0f}  steps/s"
        )
    sizes = [r["bytes"] for r in sim["with"] if r["bytes"]]
    if sizes:
        print(f"recording of {args.steps} steps: {statistics.median(sizes) / 1024:.0f} KiB")
    lat_ok = lat_ratio is not None and lat_ratio <= 1 + TARGET
    sim_ok = sim_ratio >= 1 - TARGET
    print(
        f"\nwith / without: p99 latency x{rt.fmt(lat_ratio)} ({'ok' if lat_ok else 'MISSED'}, target <= "
        f"{1 + TARGET:.2f}); --sim steps/s x{sim_ratio:.2f} ({'ok' if sim_ok else 'MISSED'}, target >= "
        f"{1 - TARGET:.2f})"
    )
    print(f"total {time.monotonic() - started:.0f} s")
    if args.json:
        Path(args.json).write_text(
            json.dumps(
                {
                    "machine": info,
                    "args": vars(args),
                    "latency": lat,
                    "sim": sim,
                    "ratios": {"p99": lat_ratio, "steps_per_s": sim_ratio},
                },
                indent=1,
            )
        )
    return 0 if lat_ok and sim_ok else 1


if __name__ == "__main__":
    sys.exit(main())
