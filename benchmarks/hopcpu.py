"""The CPU a hop costs: raw zenoh-python and minibus ping-pong through a router, per process and thread.

    python benchmarks/hopcpu.py [--rounds 2000] [--runs 2]

A ping-pong (``Stimulus`` payloads) between this process (the pinger, and the router, as
the supervisor holds it) and a ``spawn``ed child (the ponger), through a router-mode
session on a free loopback port: ``raw`` (plain zenoh-python callbacks, pre-encoded
bytes) and ``minibus`` (``Bus.publish`` / ``Bus.subscribe`` in each process's loop),
``--runs`` times in turn. For each: the round trip's p50 and mean, and the CPU a round
trip costs each process and each of its threads (``/proc/self/task/*/stat``, with the
voluntary context switches: wake-ups), and the cores that keeps busy (CPU a round trip /
mean round trip). A lock-stepped step is a chain of such hops: what one costs in CPU,
times the messages of a step, is what the step needs of the machine's cores.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import statistics
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bus as busbench  # noqa: E402  (benchmarks/bus.py)

from minibus.bus import Bus, BusSettings, Policy, open_session  # noqa: E402
from minibus.bus.schemas import Stimulus  # noqa: E402
from minibus.log import configure  # noqa: E402

run_loop = busbench.run_loop
TIMEOUT = 2.0  # s for one round trip


def threads() -> dict[tuple[str, str], tuple[float, int]]:
    """CPU seconds and voluntary context switches of each thread of this process."""
    out = {}
    tick = os.sysconf("SC_CLK_TCK")
    for tid in os.listdir("/proc/self/task"):
        try:
            fields = open(f"/proc/self/task/{tid}/stat").read().rsplit(")", 1)[1].split()
            name = open(f"/proc/self/task/{tid}/comm").read().strip()
            status = dict(line.split(":", 1) for line in open(f"/proc/self/task/{tid}/status") if ":" in line)
        except OSError:  # the thread ended
            continue
        out[(tid, name)] = ((int(fields[11]) + int(fields[12])) / tick, int(status["voluntary_ctxt_switches"]))
    return out


def per_round(before: dict, after: dict, rounds: int) -> dict[str, tuple[float, float]]:
    """µs of CPU and wake-ups a round trip, per thread name (threads of one name summed)."""
    per: dict[str, list[float]] = {}
    for key, (cpu, wakes) in after.items():
        cpu0, wakes0 = before.get(key, (0.0, 0))
        acc = per.setdefault(key[1], [0.0, 0.0])
        acc[0] += cpu - cpu0
        acc[1] += wakes - wakes0
    return {name: (1e6 * c / rounds, w / rounds) for name, (c, w) in per.items() if c or w}


def far_main(kind: str, settings: dict, conn) -> None:
    """The ponger: echoes every ping, then reports its CPU over the measured rounds."""
    configure("error")
    session = open_session(BusSettings(**settings))

    async def main() -> None:
        bus = Bus(session, "bench", busbench.VOCAB)
        await bus.start()
        entities = []
        try:
            if kind == "raw":
                pong = session.declare_publisher(busbench.PONG)
                entities = [session.declare_subscriber(busbench.PING, lambda s: pong.put(s.payload.to_bytes())), pong]
            else:
                bus.subscribe(busbench.MPING, Stimulus, lambda m: bus.publish(busbench.MPONG, m), policy=Policy.FIFO)
            conn.send(("ready",))
            await asyncio.to_thread(conn.recv)  # measuring starts
            before, cpu0 = threads(), time.process_time()
            rounds = await asyncio.to_thread(conn.recv)  # measuring ended
            cpu = time.process_time() - cpu0
            conn.send(("result", 1e6 * cpu / rounds, per_round(before, threads(), rounds)))
        finally:
            for entity in entities:
                entity.undeclare()
            await bus.close()

    try:
        run_loop(main())
    except Exception as exc:  # noqa: BLE001 - report, never hang the parent
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
    finally:
        session.close()
        conn.close()


async def near(session, kind: str, rounds: int, warmup: int, start, stop) -> tuple[list[int], float, dict]:
    """Ping ``rounds`` times after ``warmup``; RTTs (ns), CPU µs a round trip, per thread."""
    bus = Bus(session, "bench", busbench.VOCAB)
    await bus.start()
    rtts: list[int] = []
    try:
        if kind == "raw":
            got = threading.Event()
            sub = session.declare_subscriber(busbench.PONG, lambda s: got.set())
            pub = session.declare_publisher(busbench.PING)
            payload = busbench.message(1).model_dump_json().encode()
            busbench.wait_matched(session, busbench.PING)

            def ping(n: int, out: list | None) -> None:
                for _ in range(n):
                    got.clear()
                    t = time.perf_counter_ns()
                    pub.put(payload)
                    if not got.wait(TIMEOUT):
                        raise TimeoutError("no raw pong")
                    if out is not None:
                        out.append(time.perf_counter_ns() - t)

            try:
                ping(warmup, None)
                start()
                before, cpu0 = threads(), time.process_time()
                await asyncio.to_thread(ping, rounds, rtts)  # the loop waits meanwhile: nothing else runs
            finally:
                sub.undeclare()
                pub.undeclare()
        else:
            got_async = asyncio.Event()
            bus.subscribe(busbench.MPONG, Stimulus, lambda m: got_async.set(), policy=Policy.FIFO)
            busbench.wait_matched(session, busbench.MPING)
            msg = busbench.message(1)

            async def ping(n: int, out: list | None) -> None:
                for _ in range(n):
                    got_async.clear()
                    t = time.perf_counter_ns()
                    bus.publish(busbench.MPING, msg)
                    await asyncio.wait_for(got_async.wait(), TIMEOUT)
                    if out is not None:
                        out.append(time.perf_counter_ns() - t)

            await ping(warmup, None)
            start()
            before, cpu0 = threads(), time.process_time()
            await ping(rounds, rtts)
        cpu = time.process_time() - cpu0
        stop()
        return rtts, 1e6 * cpu / rounds, per_round(before, threads(), rounds)
    finally:
        await bus.close()


def once(kind: str, port: int, rounds: int, warmup: int) -> dict:
    conn, child = busbench._SPAWN.Pipe()
    proc = busbench._SPAWN.Process(
        target=far_main, daemon=True, args=(kind, busbench.settings_for("router", "far", port).model_dump(), child)
    )
    proc.start()
    child.close()
    session = open_session(busbench.settings_for("router", "near", port))
    try:
        busbench.expect(conn, "ready", busbench.SETUP_TIMEOUT, f"{kind} ponger")
        rtts, cpu, per = run_loop(
            near(session, kind, rounds, warmup, lambda: conn.send("start"), lambda: conn.send(rounds))
        )
        far_cpu, far_threads = busbench.expect(conn, "result", busbench.RUN_TIMEOUT, f"{kind} ponger")
    finally:
        session.close()
        busbench.reap(proc, conn)
    mean_us = statistics.fmean(rtts) / 1000
    return {
        "kind": kind,
        "p50_us": statistics.median(rtts) / 1000,
        "mean_us": mean_us,
        "near_cpu_us": cpu,
        "far_cpu_us": far_cpu,
        "near_threads": per,
        "far_threads": far_threads,
        "cores": (cpu + far_cpu) / mean_us,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=2000)
    ap.add_argument("--warmup", type=int, default=200)
    ap.add_argument("--runs", type=int, default=2)
    args = ap.parse_args(argv)
    if args.rounds < 1 or args.runs < 1 or args.warmup < 0:
        ap.error("--rounds and --runs must be positive, --warmup non-negative")
    configure("error")
    info = busbench.machine()
    print(
        f"machine: {info['nproc']} cpus, {info['cpu']}, Python {info['python']}, zenoh {info['zenoh']}; "
        f"load average {busbench.load_average()}"
    )
    port = busbench.free_port()
    router = open_session(BusSettings(mode="embedded", endpoint=f"tcp/127.0.0.1:{port}"), "router")
    results: dict[str, list[dict]] = {"raw": [], "minibus": []}
    try:
        for run in range(args.runs):
            for kind in results:
                r = once(kind, port, args.rounds, args.warmup)
                results[kind].append(r)
                print(
                    f"run {run + 1}/{args.runs} {kind:8s} RTT p50 {r['p50_us']:6.0f} µs, mean {r['mean_us']:6.0f}; "
                    f"CPU a round trip: pinger + router {r['near_cpu_us']:6.1f} µs, ponger {r['far_cpu_us']:6.1f} µs; "
                    f"{r['cores']:.2f} cores busy",
                    flush=True,
                )
                for side in ("near", "far"):
                    shown = ", ".join(
                        f"{n} {c:.0f} µs/{w:.1f} wakes"
                        for n, (c, w) in sorted(r[f"{side}_threads"].items(), key=lambda kv: -kv[1][0])
                    )
                    print(f"    {'pinger + router' if side == 'near' else 'ponger':15s} {shown}")
    finally:
        router.close()
    med = {
        k: {f: statistics.median(r[f] for r in rs) for f in ("p50_us", "near_cpu_us", "far_cpu_us", "cores")}
        for k, rs in results.items()
    }
    raw, mb = med["raw"], med["minibus"]
    print(
        f"\nmedian of {args.runs} runs: raw round trip {raw['p50_us']:.0f} µs p50, "
        f"{raw['near_cpu_us'] + raw['far_cpu_us']:.0f} µs of CPU ({raw['cores']:.2f} cores busy); "
        f"minibus {mb['p50_us']:.0f} µs p50, {mb['near_cpu_us'] + mb['far_cpu_us']:.0f} µs of CPU "
        f"({mb['cores']:.2f} cores); minibus / raw CPU x{(mb['near_cpu_us'] + mb['far_cpu_us']) / (raw['near_cpu_us'] + raw['far_cpu_us']):.2f}"
    )
    print(f"load average at the end {busbench.load_average()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
