"""Where a multi-process ``--sim`` step goes: CPU and wake-ups per process and thread.

    python benchmarks/mpstep.py [--steps 3000] [--window 10] [--baseline DIR] [--runs 1]

Runs ``minibus up --sim --steps S --seed 0`` (``config/robot.yaml`` on a free loopback
port, ``MINIBUS_LOG_FORMAT=json``, log level info: the supervisor's ``child_started``
lines name each child's pid) and samples ``/proc/PID/task/TID/stat`` (user+sys jiffies)
and ``/proc/PID/task/TID/status`` (voluntary context switches: how often a thread went
to sleep, i.e. was woken again) of every process of the command's process group, once
at 2 s into the steps and once ``--window`` s later. Prints, per process (group) and
thread: CPU ms and wake-ups *a step* over that window (the steps done in it are the
window times the run's step rate, from the clock's ``clock_finished``), and the clock's
per-phase seconds. ``--baseline DIR`` runs another source tree too, interleaved
(A B A B ... ``--runs`` times). Linux only.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bus as busbench  # noqa: E402  (benchmarks/bus.py)
import runtime as rtbench  # noqa: E402  (benchmarks/runtime.py)

REPO = Path(__file__).resolve().parents[1]
TICK = os.sysconf("SC_CLK_TCK")


def group_pids(pgid: int) -> list[int]:
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                fields = Path(f"/proc/{d}/stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[2]) == pgid:
                out.append(int(d))
    return out


def sample(pids: list[int]) -> dict[tuple[int, str], tuple[int, int]]:
    """(pid, thread name) -> (user+sys jiffies, voluntary context switches), summed over
    the threads of that name."""
    out: dict[tuple[int, str], list[int]] = defaultdict(lambda: [0, 0])
    for pid in pids:
        try:
            tids = os.listdir(f"/proc/{pid}/task")
        except OSError:
            continue
        for tid in tids:
            try:
                stat = Path(f"/proc/{pid}/task/{tid}/stat").read_text()
                status = Path(f"/proc/{pid}/task/{tid}/status").read_text()
            except OSError:
                continue
            name = stat[stat.index("(") + 1 : stat.rindex(")")]
            fields = stat.rsplit(")", 1)[1].split()
            vol = next(
                int(line.split()[1]) for line in status.splitlines() if line.startswith("voluntary_ctxt_switches")
            )
            acc = out[(pid, thread_kind(name))]
            acc[0] += int(fields[11]) + int(fields[12])
            acc[1] += vol
    return {k: (v[0], v[1]) for k, v in out.items()}


def thread_kind(name: str) -> str:
    """The thread's Linux name: Zenoh names its runtime threads (``rx-0``, ``tx-0``,
    ``app-0``, ``acc-0``, ...); every Python thread (the loop, a bus's sender thread) is
    ``python``."""
    return name


def run_one(tmp: Path, name: str, steps: int, window: float, tree: Path) -> dict[str, Any]:
    cfg, env = rtbench.sim_run_setup(tmp, name, tree)
    err = tmp / f"{name}.err"
    with open(err, "w") as fe:
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "minibus.cli.main",
                "up",
                "--config",
                str(cfg),
                "--sim",
                "--seed",
                "0",
                "--steps",
                str(steps),
                "--log-level",
                "info",
            ],
            cwd=tree,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=fe,
            start_new_session=True,
        )
    try:
        deadline = time.monotonic() + 120
        while "clock" not in err.read_text() or "service_started" not in err.read_text():
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"{name}: no start ({err})")
            time.sleep(0.05)
        # wait for the first step: the robot is up once the clock ticks (its phases log nothing: wait)
        while not any(
            e.get("event") == "service_started" and e.get("service") == "idle_motion"
            for e in rtbench.json_events(err.read_text())
        ):
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"{name}: no start ({err})")
            time.sleep(0.05)
        time.sleep(2.0)
        pids = group_pids(proc.pid)
        a, ta = sample(pids), time.monotonic()
        time.sleep(window)
        b, tb = sample(pids), time.monotonic()
        if proc.poll() is not None:
            raise RuntimeError(f"{name}: the run ended inside the window: give it more --steps")
        proc.wait(timeout=300)
    finally:
        try:
            os.killpg(proc.pid, 9)
        except (ProcessLookupError, PermissionError):
            pass
    events = rtbench.json_events(err.read_text())
    fin = [e for e in events if e.get("event") == "clock_finished"]
    if not fin:
        raise RuntimeError(f"{name}: no clock_finished ({err})")
    names = {e["pid"]: e["child"] for e in events if e.get("event") == "child_started"}
    names[proc.pid] = "supervisor"
    rate = fin[-1]["steps"] / fin[-1]["seconds"]
    n = rate * (tb - ta)
    rows: dict[str, dict[str, list[float]]] = defaultdict(dict)
    for (pid, kind), (j1, v1) in b.items():
        j0, v0 = a.get((pid, kind), (0, 0))
        rows[names.get(pid, str(pid))][kind] = [1000 * (j1 - j0) / TICK / n, (v1 - v0) / n]
    return {
        "steps": fin[-1]["steps"],
        "seconds": fin[-1]["seconds"],
        "ms_per_step": 1000 / rate,
        "phases": fin[-1]["phases"],
        "window_steps": n,
        "procs": rows,
    }


def show(label: str, r: dict[str, Any]) -> None:
    print(
        f"\n{label}: {r['steps']} steps in {r['seconds']:.2f} s, {r['ms_per_step']:.2f} ms a step; "
        f"phases (s): {r['phases']}; window {r['window_steps']:.0f} steps"
    )
    print(f"  {'process':12s} {'thread':16s} {'CPU ms/step':>11s} {'wakes/step':>10s}")
    total = 0.0
    for proc, threads in sorted(r["procs"].items()):
        cpu = sum(v[0] for v in threads.values())
        wakes = sum(v[1] for v in threads.values())
        total += cpu
        print(f"  {proc:12s} {'(all)':16s} {cpu:11.3f} {wakes:10.1f}")
        for kind, (c, w) in sorted(threads.items(), key=lambda kv: -kv[1][0]):
            if c >= 0.05 or w >= 0.5:
                print(f"  {'':12s} {kind:16s} {c:11.3f} {w:10.1f}")
    print(f"  {'total':12s} {'':16s} {total:11.3f}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--window", type=float, default=10.0, help="s of sampling (default 10)")
    p.add_argument("--baseline", type=Path, default=None, metavar="DIR")
    p.add_argument("--runs", type=int, default=1)
    p.add_argument("--json", default=None, metavar="PATH")
    args = p.parse_args(argv)
    info = busbench.machine()
    print(f"machine: {info['nproc']} cpus, {info['cpu']}; load average {os.getloadavg()[0]:.1f}", file=sys.stderr)
    out: dict[str, list] = {"after": [], "before": []}
    with tempfile.TemporaryDirectory(prefix="minibus-mpstep-") as tmpdir:
        tmp = Path(tmpdir)
        for i in range(args.runs):
            out["after"].append(run_one(tmp, f"a{i}", args.steps, args.window, REPO))
            show(f"this tree, run {i + 1}", out["after"][-1])
            if args.baseline is not None:
                out["before"].append(run_one(tmp, f"b{i}", args.steps, args.window, args.baseline.resolve()))
                show(f"baseline {args.baseline}, run {i + 1}", out["before"][-1])
    print(f"\nload average at the end {' '.join(f'{x:.1f}' for x in os.getloadavg())}")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
