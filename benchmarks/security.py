"""What securing the bus costs: `minibus up --sim` open and with `--security`, side by side.

    python benchmarks/security.py                 # 3 rounds of 300 steps each way
    python benchmarks/security.py --steps 600 --rounds 5 --json security.json

Each round runs the robot of config/robot.yaml twice, open (tcp/) and secured (mutual TLS,
one session per service, the ACL of `minibus security init`), alternating which goes
first, on a free loopback port each. Reported per case: the lock-stepped steps' wall time
(the supervisor's "N steps in X s"), steps/s, and the whole command's wall time (start,
certificates loaded, TLS handshakes, stop). The ratios secured/open are what to compare;
the absolute numbers depend on the machine's load. Every run is bounded (300 s).
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from minibus.run.endpoints import free_port

REPO = Path(__file__).resolve().parents[1]


def run(steps: int, security: str | None) -> tuple[float, float]:
    argv = [
        sys.executable,
        "-m",
        "minibus.cli.main",
        "up",
        "--sim",
        "--steps",
        str(steps),
        "--endpoint",
        f"tcp/127.0.0.1:{free_port()}",
    ]
    if security:
        argv += ["--security", security]
    t0 = time.perf_counter()
    res = subprocess.run(argv, capture_output=True, text=True, timeout=300, cwd=REPO)
    wall = time.perf_counter() - t0
    m = re.search(r"minibus: (\d+) steps in ([0-9.]+) s", res.stderr)
    if res.returncode != 0 or not m:
        raise SystemExit(f"run failed ({res.returncode}): {res.stderr[-1500:]}")
    return float(m.group(2)), wall


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--json", default=None, help="write the results here")
    args = p.parse_args()
    with tempfile.TemporaryDirectory(prefix="minibus-bench-sec-") as tmp:
        sec = str(Path(tmp) / "security")
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "minibus.cli.main", "security", "init", sec],
            check=True,
            capture_output=True,
            timeout=120,
            cwd=REPO,
        )
        init_s = time.perf_counter() - t0
        results: dict[str, list[tuple[float, float]]] = {"open": [], "secured": []}
        for i in range(args.rounds):
            order = [("open", None), ("secured", sec)] if i % 2 == 0 else [("secured", sec), ("open", None)]
            for name, directory in order:
                results[name].append(run(args.steps, directory))
                print(
                    f"round {i + 1}/{args.rounds} {name}: steps {results[name][-1][0]:.2f} s, "
                    f"command {results[name][-1][1]:.2f} s",
                    file=sys.stderr,
                    flush=True,
                )
    out = {"steps": args.steps, "rounds": args.rounds, "security_init_s": round(init_s, 2)}
    for name, rows in results.items():
        steps_s = statistics.median(r[0] for r in rows)
        out[name] = {
            "steps_wall_s": round(steps_s, 3),
            "steps_per_s": round(args.steps / steps_s, 1),
            "command_wall_s": round(statistics.median(r[1] for r in rows), 2),
        }
    out["ratio_steps_wall"] = round(out["secured"]["steps_wall_s"] / out["open"]["steps_wall_s"], 2)
    out["ratio_command_wall"] = round(out["secured"]["command_wall_s"] / out["open"]["command_wall_s"], 2)
    print(json.dumps(out, indent=1))
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
