"""Benchmark of the dopamine model (not a test): run ``python benchmarks/model.py``.

Measures, in one run:

1. steps per second of :class:`minibus.model.dopamine.DopamineEngine` (4 processes,
   stimuli appearing and disappearing, rewards, learning on);
2. wall time of ``minibus train --rounds 1000`` (a subprocess, start-up included) and of
   the training alone; side by side, the same command of a ``--baseline`` revision
   (default 1f067b1), extracted with ``git archive`` into a temporary
   directory, alternating runs (``--repeat`` each, median);
3. how the cost of one engine step grows with the number of processes: 4, 6, 8 and 10
   processes, i.e. 16 to 1024 situations (the extra processes are copies of the paper's
   four with their own names).

Prints a Markdown table (the figures recorded in benchmarks/README.md).
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from minibus.experiments import selection  # noqa: E402
from minibus.model.config import DEFAULT_CONFIG_PATH, ModelConfig, load_yaml  # noqa: E402
from minibus.model.dopamine import DopamineEngine  # noqa: E402


def config_with(n: int) -> ModelConfig:
    raw = load_yaml(DEFAULT_CONFIG_PATH)
    base = raw["processes"]
    procs = []
    for i in range(n):
        p = dict(base[i % len(base)])
        if i >= len(base):
            tag = f"_{i // len(base)}"
            for key in ("name", "deficit", "stimulus", "action"):
                p[key] = f"{p[key]}{tag}"
        procs.append(p)
    raw["processes"] = procs
    return ModelConfig.from_mapping(raw)


def engine_steps(cfg: ModelConfig, steps: int, seed: int = 0) -> float:
    """Seconds per step of the engine fed with a random but realistic input stream."""
    rng = np.random.default_rng(seed)
    eng = DopamineEngine(cfg)
    A = eng.A
    perceived = np.zeros(A, dtype=bool)
    deficits = rng.uniform(0, 100, A)
    flips = rng.random((steps, A)) < 0.01  # a stimulus changes every ~100 s
    rewards = (rng.random((steps, A)) < 0.005) * 10.0
    t0 = time.perf_counter()
    for i in range(steps):
        perceived ^= flips[i]
        eng.step(perceived, deficits, reduction=rewards[i])
    return (time.perf_counter() - t0) / steps


def _train_once(rounds: int, root: Path) -> float:
    env = dict(os.environ, PYTHONPATH=str(root))
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "model.npz")
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "minibus.cli.main", "train", "--rounds", str(rounds), "--out", out],
            check=True,
            cwd=root,
            env=env,
            stdout=subprocess.DEVNULL,
        )
        return time.perf_counter() - t0


def train_side_by_side(rounds: int, baseline: str, repeat: int) -> tuple[float, float]:
    """Median wall time of ``minibus train`` here and at ``baseline``, runs alternating."""
    with tempfile.TemporaryDirectory() as tmp:
        archive = subprocess.run(["git", "archive", baseline], cwd=ROOT, check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
        now, base = [], []
        for _ in range(repeat):
            base.append(_train_once(rounds, Path(tmp)))
            now.append(_train_once(rounds, ROOT))
    return float(np.median(now)), float(np.median(base))


def train_wall(rounds: int) -> tuple[float, float]:
    wall = _train_once(rounds, ROOT)
    eng = DopamineEngine(config_with(4))
    t0 = time.perf_counter()
    selection.train(eng, selection.SelectionParams(), np.random.default_rng(7), rounds=rounds)
    return wall, time.perf_counter() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000, help="engine steps per measurement")
    ap.add_argument("--rounds", type=int, default=1000, help="training rounds")
    ap.add_argument("--baseline", default="1f067b1", help="revision to compare training with")
    ap.add_argument("--repeat", type=int, default=3, help="train runs of each, alternating")
    args = ap.parse_args()

    print(
        f"machine: {platform.processor() or platform.machine()}, "
        f"python {platform.python_version()}, numpy {np.__version__}, "
        f"{os.cpu_count()} cpus"
    )
    per_step = engine_steps(config_with(4), args.steps)
    print("\n| measure | value |\n|---|---|")
    print(f"| engine steps per second (4 processes) | {1 / per_step:,.0f} |")
    wall, inproc = train_wall(args.rounds)
    print(f"| `minibus train --rounds {args.rounds}` wall time | {wall:.2f} s |")
    print(f"| training alone ({args.rounds} selection rounds, in process) | {inproc:.2f} s |")
    now, base = train_side_by_side(args.rounds, args.baseline, args.repeat)
    print(f"| `minibus train --rounds {args.rounds}`, median of {args.repeat}, this tree | {now:.2f} s |")
    print(f"| the same at {args.baseline} (side by side) | {base:.2f} s |")
    print(f"| ratio this tree / {args.baseline} | {now / base:.2f} |")

    print("\n| processes | situations | channels | µs per step | µs per step / process |")
    print("|---|---|---|---|---|")
    for n in (4, 6, 8, 10):
        cfg = config_with(n)
        s = engine_steps(cfg, args.steps // 2)
        print(f"| {n} | {2**n} | {2**n * n} | {s * 1e6:.1f} | {s * 1e6 / n:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
