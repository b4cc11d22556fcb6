"""Direct puts against the sender thread's hand-over, side by side in one run.

    python benchmarks/direct.py [--rounds 3000] [--blocks 15] [--warmup 300] [--json PATH]

Routed ping-pong (this process: the router and the pinger; a ``spawn`` child: the ponger),
three kinds on the same two sessions alternating in ``--blocks`` blocks: ``raw``
(zenoh-python alone), ``direct`` (a ``Bus`` whose idle sender puts on the loop's thread)
and ``thread`` (a ``Bus`` whose ``Sender`` has no session to probe, so every put goes
through its thread). Prints the pooled p50/p99 of each kind, the medians of the
per-block p50 ratios, and how many puts each sender made directly and through its thread
(a check that the two minibus kinds are what they say). Loopback, free ports, no
scouting; every wait has a timeout.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import multiprocessing as mp
import os
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bus as busbench  # noqa: E402  (benchmarks/bus.py): pingers, machine info, free ports

from minibus.bus import Bus, BusSettings, Policy, Sender, open_session  # noqa: E402
from minibus.bus.schemas import Stimulus  # noqa: E402
from minibus.log import configure  # noqa: E402

try:
    from minibus.run.loop import run as run_loop  # the loop minibus runs on (uvloop where installed)
except ImportError:  # a tree from before minibus.run.loop (a baseline)
    run_loop = asyncio.run

TPING, TPONG = "mini/bench/stimulus/tping", "mini/bench/stimulus/tpong"  # the thread-only buses' keys
_SPAWN = mp.get_context("spawn")


def far_main(settings: dict, conn) -> None:
    configure("error")
    session = open_session(BusSettings(**settings))
    try:
        conn.send(("result", run_loop(far(session, conn))))
    except Exception as exc:  # noqa: BLE001 - report, never hang the parent
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
    finally:
        session.close()


async def far(session, conn) -> dict:
    direct = Bus(session, "bench", busbench.VOCAB)
    thread = Bus(session, "bench", busbench.VOCAB, sender=Sender("bench-thread"))  # no session: never direct
    await direct.start()
    await thread.start()
    pong = session.declare_publisher(busbench.PONG)
    raw = session.declare_subscriber(busbench.PING, lambda s: pong.put(s.payload.to_bytes()))
    try:
        direct.subscribe(busbench.MPING, Stimulus, lambda m: direct.publish(busbench.MPONG, m), policy=Policy.FIFO)
        thread.subscribe(TPING, Stimulus, lambda m: thread.publish(TPONG, m), policy=Policy.FIFO)
        conn.send(("ready",))
        await asyncio.to_thread(conn.poll, 300.0)
        return {"direct": counts(direct), "thread": counts(thread)}
    finally:
        raw.undeclare()
        pong.undeclare()
        sender = thread._sender
        await direct.close()
        await thread.close()
        sender.close(0.5)


def counts(bus: Bus) -> tuple[int, int]:
    s = bus._sender
    return (s.direct, s.queued) if s is not None else (0, 0)


async def near(session, blocks: int, block_rounds: int, warmup: int) -> dict:
    total = warmup + blocks * block_rounds
    raw = busbench.RawPinger(session, total)
    direct = Bus(session, "bench", busbench.VOCAB)
    thread_sender = Sender("bench-thread")
    thread = Bus(session, "bench", busbench.VOCAB, sender=thread_sender)
    await direct.start()
    await thread.start()
    out: dict = {"raw": [], "direct": [], "thread": []}
    try:
        pingers = {
            "direct": busbench.MinibusPinger(direct, total),
            "thread": busbench.MinibusPinger(thread, total, ping=TPING, pong=TPONG),
        }
        raw.contact()
        raw.block(warmup)
        for p in pingers.values():
            await p.contact()
            await p.block(warmup)
        for _ in range(blocks):
            out["raw"].append(raw.block(block_rounds))
            for kind, p in pingers.items():
                out[kind].append(await p.block(block_rounds))
        out["counts"] = {"direct": counts(direct), "thread": counts(thread)}
        return out
    finally:
        raw.close()
        await direct.close()
        await thread.close()
        thread_sender.close(0.5)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3000, help="measured round trips of each kind (default 3000)")
    ap.add_argument("--blocks", type=int, default=15, help="blocks the kinds alternate in (default 15)")
    ap.add_argument("--warmup", type=int, default=300, help="warm-up round trips of each kind (default 300)")
    ap.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    args = ap.parse_args(argv)
    configure("error")
    load0 = os.getloadavg()
    port = busbench.free_port()
    router = open_session(BusSettings(mode="embedded", endpoint=f"tcp/127.0.0.1:{port}"), "router")
    try:
        conn, child = _SPAWN.Pipe()
        proc = _SPAWN.Process(
            target=far_main, args=(busbench.settings_for("router", "far", port).model_dump(), child), daemon=True
        )
        proc.start()
        child.close()
        if not conn.poll(busbench.SETUP_TIMEOUT) or conn.recv()[0] != "ready":
            raise SystemExit("direct.py: the ponger did not start")
        session = open_session(busbench.settings_for("router", "near", port))
        try:
            res = run_loop(near(session, args.blocks, max(1, args.rounds // args.blocks), args.warmup))
        finally:
            session.close()
            conn.send(("stop",))
            far_counts = conn.recv()[1] if conn.poll(10) else {}
            proc.join(5)
            if proc.is_alive():
                proc.kill()
    finally:
        router.close()
    load1 = os.getloadavg()
    p50 = busbench.percentile
    summary: dict = {"load_start": load0, "load_end": load1, "counts_near": res["counts"], "counts_far": far_counts}
    info = busbench.machine()
    summary["machine"] = info
    print(
        f"machine: {info['nproc']} cpus, {info['cpu']}, Python {info['python']}, zenoh {info['zenoh']}; load average "
        f"{' '.join(f'{x:.2f}' for x in load0)} (start), {' '.join(f'{x:.2f}' for x in load1)} (end)"
    )
    print(
        f"routed ping-pong, {args.blocks} blocks of {max(1, args.rounds // args.blocks)} round trips of each kind, "
        f"alternating raw/direct/thread, after {args.warmup} warm-up"
    )
    print(f"\n{'kind':8} {'p50 us':>8} {'p99 us':>8}")
    for kind in ("raw", "direct", "thread"):
        rtts = [x for b in res[kind] for x in b]
        summary[kind] = {"p50_us": p50(rtts, 0.5), "p99_us": p50(rtts, 0.99)}
        print(f"{kind:8} {p50(rtts, 0.5):8.1f} {p50(rtts, 0.99):8.1f}")
    ratios = {}
    for a, b in (("direct", "raw"), ("thread", "raw"), ("direct", "thread")):
        per_block = [p50(x, 0.5) / p50(y, 0.5) for x, y in zip(res[a], res[b])]
        ratios[f"{a}/{b}"] = statistics.median(per_block)
    summary["ratios"] = ratios
    print("\np50 ratios (median of the blocks' ratios): " + ", ".join(f"{k} x{v:.2f}" for k, v in ratios.items()))
    print(f"puts (direct, through the thread): near {res['counts']}, far {far_counts}")
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
