"""Benchmark of ``minibus experiment wellbeing`` (not a test): ``python benchmarks/wellbeing.py``.

The experiment runs the whole robot in one process for every run (the Fig. 8 run and
4 policies x 2 users x ``--seeds`` baseline runs of 300 steps). This runs it side by side
with ``--jobs 1`` (the runs one after the other) and ``--jobs 2`` (two loky worker
processes), each case in a fresh interpreter (``--repeat`` rounds, interleaved, the order
rotating), from the same trained model (trained once, before the clock starts), and
checks that both give the same metrics, bit for bit. For each case: wall seconds of
``wellbeing.run`` (worker start-up included), robot runs/s, robot-steps/s, and CPU
seconds a robot run over the case's process and its workers. Prints a Markdown table and
the load average before and after (on a shared machine wall time says how busy the CPUs
were, CPU time what the experiment cost).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
import bus as busbench  # noqa: E402  benchmarks/bus.py: machine info


def case(model: str, seeds: int, jobs: int) -> dict:
    """One case, in this (fresh) process: the experiment from ``model``."""
    import numpy as np

    from minibus.experiments import wellbeing
    from minibus.experiments.runner import load_setup
    from minibus.model import persistence
    from minibus.model.dopamine import DopamineEngine

    setup = load_setup()
    engine = DopamineEngine(setup.config)
    persistence.load_into(model, engine)
    params = setup.params["wellbeing"].model_copy(update={"seeds": seeds})
    t0 = time.perf_counter()
    res = wellbeing.run(setup.config, params, np.random.default_rng(7), engine=engine, robot=setup.robot, jobs=jobs)
    wall = time.perf_counter() - t0
    if jobs > 1:  # reap the workers, so their CPU time is counted
        from joblib.externals.loky import get_reusable_executor

        get_reusable_executor().shutdown(wait=True)
    cpu = sum(
        getattr(resource.getrusage(who), f)
        for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)
        for f in ("ru_utime", "ru_stime")
    )
    runs = wellbeing.total_runs(params)
    return {
        "jobs": jobs,
        "wall": wall,
        "runs": runs,
        "steps": runs * params.steps,
        "cpu": cpu,
        "metrics": json.dumps(res.metrics, sort_keys=True),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10, help="baseline run seeds (default 10: 81 robot runs)")
    ap.add_argument("--repeat", type=int, default=1, help="rounds of every case (default 1)")
    ap.add_argument("--json", default=None, help="write the raw results here")
    ap.add_argument("--case", default=None, help=argparse.SUPPRESS)  # internal: MODEL,SEEDS,JOBS
    args = ap.parse_args()
    if args.case:
        model, seeds, jobs = args.case.split(",")
        print(json.dumps(case(model, int(seeds), int(jobs))))
        return 0
    import numpy as np

    from minibus.experiments import selection
    from minibus.experiments.runner import load_setup
    from minibus.model import persistence
    from minibus.model.dopamine import DopamineEngine

    setup = load_setup()
    engine = DopamineEngine(setup.config)
    selection.train(engine, setup.params["selection"], np.random.default_rng(7))
    tmp = Path(tempfile.mkdtemp(prefix="bench-wellbeing-"))
    model = tmp / "trained.npz"
    persistence.save(model, engine)
    load0 = os.getloadavg()
    results: dict[int, list[dict]] = {1: [], 2: []}
    order = [1, 2]
    for r in range(args.repeat):
        for jobs in order[r % 2 :] + order[: r % 2]:
            out = subprocess.run(
                [sys.executable, __file__, "--case", f"{model},{args.seeds},{jobs}"],
                capture_output=True,
                text=True,
                timeout=3600,
                cwd=ROOT,
            )
            if out.returncode != 0:
                print(out.stderr[-3000:], file=sys.stderr)
                return 1
            results[jobs].append(json.loads(out.stdout.strip().splitlines()[-1]))
    load1 = os.getloadavg()
    metrics = {res["metrics"] for rows in results.values() for res in rows}
    same = len(metrics) == 1
    print(
        f"CPU: {busbench.machine()['cpu']} ({os.cpu_count()} CPUs), Python {platform.python_version()}; "
        f"load average {load0[0]:.1f} before, {load1[0]:.1f} after"
    )
    print(
        f"{results[1][0]['runs']} robot runs of {results[1][0]['steps'] // results[1][0]['runs']} steps; "
        f"medians of {args.repeat} round(s); same metrics in every case: {same}\n"
    )
    print("| case | wall s | runs/s | robot-steps/s | vs --jobs 1 | CPU s a run |")
    print("|---|---:|---:|---:|---:|---:|")
    base = statistics.median(r["wall"] for r in results[1])
    for jobs, rows in results.items():
        wall = statistics.median(r["wall"] for r in rows)
        cpu = statistics.median(r["cpu"] / r["runs"] for r in rows)
        runs, steps = rows[0]["runs"], rows[0]["steps"]
        print(
            f"| --jobs {jobs} | {wall:.1f} | {runs / wall:.2f} | {steps / wall:.0f} | {base / wall:.2f}x | {cpu:.2f} |"
        )
    if args.json:
        Path(args.json).write_text(
            json.dumps(
                {
                    "load": [load0, load1],
                    "results": {
                        j: [{k: v for k, v in r.items() if k != "metrics"} for r in rows] for j, rows in results.items()
                    },
                    "same_metrics": same,
                },
                indent=2,
            )
        )
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
