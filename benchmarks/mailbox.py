"""The loop's side of an ordered message, without Zenoh: µs a message through the mailbox.

    python benchmarks/mailbox.py [--messages 100000] [--runs 5] [--baseline DIR]

Fills a bus's mailbox inbox with ``--messages`` ``Stimulus`` payloads (what Zenoh's
threads post: ``(subscription, bytes, key)``), then times the loop draining it: the
drain, validation with the robot's vocabulary, and the hand-over to a sync handler, as
for every remote message of an ordered subscription. Beside it, the same payloads
through ``Stimulus.model_validate_json`` alone (the validation's own share).

``--baseline DIR``: the same script on another source tree (``git archive`` of another
commit), run in turn with this tree (A B A B ..., each a fresh process), and the median
of the per-pair ratios. CPU model and load average are printed with the figures.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def cpu_model() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


async def measure(messages: int) -> dict:
    import zenoh

    from minibus.bus import Bus, Policy
    from minibus.bus.schemas import Stimulus, Vocabulary
    from minibus.log import configure

    configure("error")
    vocab = Vocabulary(stimuli=frozenset({"lights_off", "broccoli", "water", "user"}))
    payloads = [
        Stimulus(name="lights_off", present=True, t=12.5, step=i).model_dump_json().encode() for i in range(messages)
    ]
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", "[]")
    session = zenoh.open(conf)
    bus = Bus(session, "bench", vocab)
    await bus.start()
    try:
        got = []
        key = "mini/bench/stimulus/x"
        sub = bus.subscribe(key, Stimulus, got.append, policy=Policy.FIFO, maxsize=messages + 16)
        mailbox = bus._mailbox
        await asyncio.sleep(0.01)  # the consumer task waits: idle, as between bursts
        for payload in payloads:  # what on_sample leaves (Zenoh's threads)
            sub.inboxed += 1
            mailbox._inbox.append((sub, payload, key, False))
        t0 = time.perf_counter()
        while mailbox._inbox:
            mailbox._drain()
        loop_us = (time.perf_counter() - t0) / messages * 1e6
        await asyncio.sleep(0)
        if len(got) != messages or bus.stats.rejected:
            raise RuntimeError(f"{len(got)} of {messages} delivered, {bus.stats.rejected} rejected")
        ctx = vocab.context()
        t0 = time.perf_counter()
        for payload in payloads:
            Stimulus.model_validate_json(payload, context=ctx)
        validate_us = (time.perf_counter() - t0) / messages * 1e6
    finally:
        await bus.close()
        session.close()
    return {"loop_us": loop_us, "validate_us": validate_us}


def run_tree(tree: Path, messages: int) -> dict:
    """This script's measurement on ``tree``'s code, in a fresh process."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    out = subprocess.run(
        [sys.executable, __file__, "--child", "--messages", str(messages)],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tree,
    )
    if out.returncode != 0:
        raise RuntimeError(f"{tree}: {out.stderr.strip().splitlines()[-1:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--messages", type=int, default=100_000)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--baseline", type=Path, help="another source tree, measured in turn with this one")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        try:
            from minibus.run.loop import run as run_loop  # the loop minibus runs on
        except ImportError:  # a tree from before minibus.run.loop
            run_loop = asyncio.run
        print(json.dumps(run_loop(measure(args.messages))))
        return 0
    print(
        f"machine: {os.cpu_count()} cpus, {cpu_model()}, Python {platform.python_version()}; "
        f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}"
    )
    trees = [("this tree", REPO)] + ([("baseline", args.baseline.resolve())] if args.baseline else [])
    results: dict[str, list[dict]] = {name: [] for name, _ in trees}
    for run in range(args.runs):
        for name, tree in trees:
            r = run_tree(tree, args.messages)
            results[name].append(r)
            print(
                f"run {run + 1}/{args.runs} {name:9s}: loop side {r['loop_us']:.2f} µs a message "
                f"(validation alone {r['validate_us']:.2f})",
                flush=True,
            )
    for name, rs in results.items():
        print(
            f"{name:9s}: median loop side {statistics.median(r['loop_us'] for r in rs):.2f} µs a message, "
            f"validation alone {statistics.median(r['validate_us'] for r in rs):.2f}"
        )
    if args.baseline:
        ratios = [a["loop_us"] / b["loop_us"] for a, b in zip(results["this tree"], results["baseline"])]
        print(
            f"this tree / baseline, loop side: median x{statistics.median(ratios):.2f} "
            f"(pairs: {', '.join(f'{r:.2f}' for r in ratios)})"
        )
    print(f"load average at the end {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
