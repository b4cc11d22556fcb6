"""RSS of every process of the robot over a long simulated run: is memory bounded?

    python benchmarks/memory.py                          # 86,400 steps, stops after 15 min
    python benchmarks/memory.py --steps 20000 --max-seconds 300 --json memory.json

Runs ``minibus up --sim --steps N`` (the default config, a free loopback port, a temporary
state), follows the step from ``homeostasis/state`` and samples the RSS
(``/proc/<pid>/status`` VmRSS) of the supervisor and of each child every ``--sample`` s;
a child is named by the services whose heartbeat carries its pid. Per process: the RSS
after ``--warmup`` steps and at the end, the least-squares slope in KB per 1,000 steps,
and that slope extrapolated to 86,400 steps (a simulated day). A run longer than
``--max-seconds`` is stopped (SIGINT) and reported as far as it went.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import zenoh  # noqa: E402

from minibus.bus.keys import Keys  # noqa: E402
from minibus.run.endpoints import free_port  # noqa: E402

DAY = 86_400


def rss_kb(pid: int) -> int | None:
    try:
        for line in open(f"/proc/{pid}/status"):
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def children(pid: int) -> list[int]:
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(entry))
    return out


def slope(points: list[tuple[int, int]]) -> float:
    """Least-squares KB per step of (step, rss_kb) points."""
    if len(points) < 2:
        return 0.0
    n = len(points)
    mx = sum(p[0] for p in points) / n
    my = sum(p[1] for p in points) / n
    sxx = sum((p[0] - mx) ** 2 for p in points)
    return sum((p[0] - mx) * (p[1] - my) for p in points) / sxx if sxx else 0.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=DAY)
    ap.add_argument("--warmup", type=int, default=1000, help="steps before the first measured sample")
    ap.add_argument("--sample", type=float, default=2.0, help="seconds between samples")
    ap.add_argument("--max-seconds", type=float, default=900.0, help="stop the run after this long")
    ap.add_argument("--json", default=None, help="write the figures here")
    args = ap.parse_args()

    raw = yaml.safe_load((REPO / "config" / "robot.yaml").read_text())
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    raw["bus"] = {**raw.get("bus", {}), "endpoint": endpoint}
    tmp = Path(tempfile.mkdtemp(prefix="minibus-memory-"))
    (tmp / "robot.yaml").write_text(yaml.safe_dump(raw))
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "minibus.cli.main",
            "up",
            "--sim",
            "--steps",
            str(args.steps),
            "--config",
            str(tmp / "robot.yaml"),
            "--endpoint",
            endpoint,
            "--state",
            str(tmp / "state"),
            "--log-level",
            "error",
        ],
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=open(tmp / "up.err", "w"),
        start_new_session=True,
    )
    keys = Keys(raw.get("robot_id", "mini"))
    step = [0]
    names: dict[int, set[str]] = {}
    session = None
    started = time.monotonic()
    samples: dict[int, list[tuple[int, int]]] = {}
    try:
        conf = zenoh.Config()
        conf.insert_json5("mode", '"client"')
        conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
        conf.insert_json5("scouting/multicast/enabled", "false")
        for _ in range(120):
            try:
                session = zenoh.open(conf)
                break
            except zenoh.ZError:
                if proc.poll() is not None:
                    raise SystemExit(f"minibus up ended: {(tmp / 'up.err').read_text()[-2000:]}") from None
                time.sleep(0.5)
        lock = threading.Lock()

        def on_state(sample) -> None:
            try:
                s = json.loads(sample.payload.to_bytes())["step"]
            except (ValueError, KeyError):
                return
            with lock:
                step[0] = max(step[0], s)

        def on_health(sample) -> None:
            try:
                h = json.loads(sample.payload.to_bytes())
            except ValueError:
                return
            with lock:
                names.setdefault(h["pid"], set()).add(h["service"])

        subs = [
            session.declare_subscriber(keys.homeostasis_state(), on_state),
            session.declare_subscriber(keys.health("*"), on_health),
        ]
        last_print = 0.0
        while proc.poll() is None:
            time.sleep(args.sample)
            now = time.monotonic() - started
            s = step[0]
            pids = [proc.pid, *children(proc.pid)]
            if s >= args.warmup:
                for pid in pids:
                    kb = rss_kb(pid)
                    if kb is not None:
                        samples.setdefault(pid, []).append((s, kb))
            if now - last_print >= 30:
                last_print = now
                total = sum(rss_kb(p) or 0 for p in pids)
                print(f"  {now:6.0f} s  step {s:6d}  total RSS {total / 1024:7.1f} MB", file=sys.stderr, flush=True)
            if now > args.max_seconds:
                print(f"  stopping after {now:.0f} s at step {s}", file=sys.stderr, flush=True)
                os.killpg(proc.pid, signal.SIGINT)
                proc.wait(60)
                break
        for sub in subs:
            sub.undeclare()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)
        if session is not None:
            session.close()
    elapsed = time.monotonic() - started
    rows = []
    for pid, pts in samples.items():
        label = (
            "supervisor (router, clock, summary)"
            if pid == proc.pid
            else ",".join(sorted(names.get(pid, set()))) or "multiprocessing resource tracker"
        )
        k = slope(pts)
        rows.append(
            {
                "process": label,
                "pid": pid,
                "first_step": pts[0][0],
                "last_step": pts[-1][0],
                "rss_first_mb": round(pts[0][1] / 1024, 1),
                "rss_last_mb": round(pts[-1][1] / 1024, 1),
                "kb_per_1000_steps": round(k * 1000, 2),
                "extrapolated_day_growth_mb": round(k * (DAY - pts[0][0]) / 1024, 1),
            }
        )
    rows.sort(key=lambda r: (not r["process"].startswith("supervisor"), r["process"]))
    result = {
        "steps_requested": args.steps,
        "steps_reached": step[0],
        "seconds": round(elapsed, 1),
        "steps_per_second": round(step[0] / elapsed, 1),
        "processes": rows,
    }
    print(f"{'process':44s} {'steps':>13s} {'RSS MB':>13s} {'KB/1k steps':>11s} {'+MB/day':>8s}")
    for r in rows:
        print(
            f"{r['process'][:44]:44s} {r['first_step']:6d}-{r['last_step']:6d} "
            f"{r['rss_first_mb']:6.1f}-{r['rss_last_mb']:6.1f} {r['kb_per_1000_steps']:11.2f} "
            f"{r['extrapolated_day_growth_mb']:8.1f}"
        )
    print(f"{step[0]} of {args.steps} steps in {elapsed:.0f} s ({result['steps_per_second']} steps/s)")
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
