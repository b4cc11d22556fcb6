"""What ordered delivery into asyncio can reach with zenoh-python: the throughput ceiling.

    python benchmarks/ordered.py [--messages 20000] [--runs 3] [--json results.json]

Separates what the runtime costs from what zenoh-python's API allows: a raw publisher
floods one key (``--messages`` ``Stimulus`` payloads) through a router-mode session in
this process, and a child receives them in one of these ways: ``callback`` (zenoh-python's
default, counting), ``inline`` (``Callback(indirect=False)``, the only handler that keeps
the order across subscriptions), ``inline+kept`` (the Zenoh thread keeping its thread
state, :mod:`minibus.bus.threadstate`), ``inline+loop`` and ``inline+kept+loop`` (handed
to an asyncio loop as the mailbox does), ``inline+kept+loop+validate`` (and pydantic
validation), ``channel+loop`` (a ``FifoChannel`` and a reader thread, as
:mod:`minibus.bus.stream`) and ``minibus`` (an ordered ``Bus`` subscription).
Messages/s = received / (last arrival - first put); each case's ratio is the median of
its per-round ratios to ``callback``. Loopback, a free port, every wait bounded.
"""

from __future__ import annotations

import argparse
import asyncio
import collections
import json
import statistics
import sys
import threading
import time
from pathlib import Path

import zenoh

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bus as busbench  # noqa: E402  (benchmarks/bus.py: settings, blast, machine)

from minibus.bus import (  # noqa: E402
    Bus,
    BusSettings,
    Policy,
    open_session,
    threadstate,  # noqa: E402
)
from minibus.bus.schemas import Stimulus  # noqa: E402
from minibus.log import configure  # noqa: E402

try:
    from minibus.run.loop import run as run_loop  # the loop minibus runs on (uvloop where installed)
except ImportError:  # a tree from before minibus.run.loop (a baseline)
    run_loop = asyncio.run

CASES = (
    "callback",
    "inline",
    "inline+kept",
    "inline+loop",
    "inline+kept+loop",
    "inline+kept+loop+validate",
    "channel+loop",
    "minibus",
)
KEY = busbench.DATA


class _Count:
    def __init__(self, messages: int) -> None:
        self.n, self.last, self.messages = 0, 0, messages
        self.done = threading.Event()

    def hit(self, k: int = 1) -> None:
        self.n += k
        self.last = time.perf_counter_ns()
        if self.n >= self.messages:
            self.done.set()


async def _loop_case(session: zenoh.Session, kind: str, count: _Count, conn) -> list:
    """The cases with an asyncio consumer; returns what must be undeclared."""
    loop = asyncio.get_running_loop()
    if kind == "minibus":
        bus = Bus(session, "bench", busbench.VOCAB)
        await bus.start()
        bus.subscribe(KEY, Stimulus, lambda msg: count.hit(), policy=Policy.FIFO, maxsize=count.messages + 16)
        conn.send(("ready",))
        await _wait(count)
        await bus.close()
        return []
    validate = kind.endswith("+validate")
    inbox: collections.deque = collections.deque()
    state = {"scheduled": False}

    def drain() -> None:
        state["scheduled"] = False
        n = 0
        while inbox:
            payload = inbox.popleft()
            if validate:
                Stimulus.model_validate_json(payload)
            n += 1
        count.hit(n)

    if kind == "channel+loop":
        sub = session.declare_subscriber(KEY, zenoh.handlers.FifoChannel(100_000))

        def reader() -> None:  # blocks in recv() without the GIL, then takes what is there
            while True:
                try:
                    sample = sub.handler.recv()
                except Exception:  # noqa: BLE001 - undeclared: the channel is closed
                    return
                batch = [sample.payload.to_bytes()]
                while (more := sub.handler.try_recv()) is not None:
                    batch.append(more.payload.to_bytes())
                inbox.extend(batch)
                if not state["scheduled"]:
                    state["scheduled"] = True
                    loop.call_soon_threadsafe(drain)

        threading.Thread(target=reader, daemon=True).start()
    else:

        def on_sample(sample: zenoh.Sample) -> None:
            inbox.append(sample.payload.to_bytes())
            if not state["scheduled"]:
                state["scheduled"] = True
                loop.call_soon_threadsafe(drain)

        cb = threadstate.kept(on_sample) if "+kept" in kind else on_sample
        sub = session.declare_subscriber(KEY, zenoh.handlers.Callback(cb, indirect=False))
    conn.send(("ready",))
    await _wait(count)
    return [sub]


async def _wait(count: _Count) -> None:
    deadline = time.monotonic() + busbench.RUN_TIMEOUT
    while not count.done.is_set() and time.monotonic() < deadline and not busbench.idle(count.last):
        await asyncio.sleep(0.05)


def far_main(kind: str, settings: dict, messages: int, conn) -> None:
    configure("error")
    session = open_session(BusSettings(**settings))
    count = _Count(messages)
    try:
        if kind in ("callback", "inline", "inline+kept"):
            hit = lambda s: count.hit()  # noqa: E731
            handler = (
                hit
                if kind == "callback"
                else zenoh.handlers.Callback(threadstate.kept(hit) if kind == "inline+kept" else hit, indirect=False)
            )
            subs = [session.declare_subscriber(KEY, handler)]
            conn.send(("ready",))
            deadline = time.monotonic() + busbench.RUN_TIMEOUT
            while not count.done.wait(0.05) and time.monotonic() < deadline and not busbench.idle(count.last):
                pass
        else:
            subs = run_loop(_loop_case(session, kind, count, conn))
        for sub in subs:
            sub.undeclare()
        conn.send(("result", {"received": count.n, "last_ns": count.last or time.perf_counter_ns()}))
    except Exception as exc:  # noqa: BLE001 - report, never hang the parent
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
    finally:
        session.close()
        conn.close()


def once(kind: str, port: int, messages: int) -> float:
    conn, child = busbench._SPAWN.Pipe()
    proc = busbench._SPAWN.Process(
        target=far_main,
        daemon=True,
        args=(kind, busbench.settings_for("router", "far", port).model_dump(), messages, child),
    )
    proc.start()
    child.close()
    session = open_session(busbench.settings_for("router", "near", port))
    try:
        busbench.expect(conn, "ready", busbench.SETUP_TIMEOUT, f"{kind} receiver")
        busbench.wait_matched(session, KEY)
        t0 = busbench.near_raw_blast(session, messages)
        got = busbench.expect(conn, "result", busbench.RUN_TIMEOUT + 10, f"{kind} receiver")
    finally:
        session.close()
        busbench.reap(proc, conn)
    elapsed = (got["last_ns"] - t0) / 1e9
    return got["received"] / elapsed if elapsed > 0 else 0.0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--messages", type=int, default=20000)
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--json", metavar="PATH", help="write the results here")
    args = p.parse_args(argv)
    m = busbench.machine()
    print(f"machine: {m.get('cpus')} cpus, {m.get('cpu')}; load average {busbench.load_average()}", flush=True)
    port = busbench.free_port()
    router = open_session(BusSettings(mode="embedded", endpoint=f"tcp/127.0.0.1:{port}"), "router")
    rates: dict[str, list[float]] = {k: [] for k in CASES}
    try:
        for r in range(args.runs):
            for kind in CASES:
                rates[kind].append(once(kind, port, args.messages))
            print(f"round {r + 1}/{args.runs}: " + ", ".join(f"{k} {rates[k][-1]:,.0f}/s" for k in CASES), flush=True)
    finally:
        router.close()
    out = {"machine": m, "messages": args.messages, "runs": args.runs, "cases": {}}
    print(f"\n{'case':<22} {'msgs/s (median)':>16} {'/ callback':>11}")
    for kind in CASES:
        ratios = [x / c if c else 0.0 for x, c in zip(rates[kind], rates["callback"])]
        out["cases"][kind] = {
            "msgs_per_s": statistics.median(rates[kind]),
            "runs": rates[kind],
            "ratio": statistics.median(ratios),
            "run_ratios": ratios,
        }
        print(f"{kind:<22} {statistics.median(rates[kind]):>16,.0f} {statistics.median(ratios):>10.3f}x")
    print(f"load average at the end {busbench.load_average()}")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
