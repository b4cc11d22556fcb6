"""Bus benchmark: raw zenoh-python against the typed minibus layer, peer-to-peer and routed.

    python benchmarks/bus.py [--rounds 2000] [--messages 20000] [--json results.json]

Measures, in one run, for small messages (a ``Stimulus``, about 70 bytes of JSON):

* ping-pong round-trip latency (p50, p99) over ``--rounds`` round trips after a warm-up;
* one-way throughput: ``--messages`` messages sent as fast as possible, messages/s =
  delivered / (last arrival - first send);

through (a) raw zenoh-python (plain callbacks, ``threading.Event``, pre-encoded bytes) and
(b) minibus ``Bus`` objects in asyncio loops (``Bus.publish`` serialises with pydantic,
``Bus.subscribe`` validates with the robot's vocabulary and hands over through the
``Mailbox``), each peer-to-peer and through a router-mode session (the embedded router of
``minibus up``). Every case uses ``minibus.bus.BusSettings``/``open_session``, so the
transport is identical; only loopback, explicit endpoints on free ports, no scouting.

Process layout (the realistic one: every service is its own process): the pinger /
publisher runs in this process (and, in router mode, the router too, like the
supervisor); the ponger / receiver runs in a child process started with ``spawn``.
Cross-process times use ``time.perf_counter_ns`` (CLOCK_MONOTONIC, system-wide on Linux).
Every wait has a timeout; every session is closed.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import multiprocessing as mp
import os
import platform
import socket
import statistics
import sys
import threading
import time
from typing import Any

import zenoh

from minibus.bus import Bus, BusSettings, Policy, open_session
from minibus.log import configure
from minibus.schemas import Stimulus, Vocabulary

PING, PONG, DATA = "mini/bench/stimulus/ping", "mini/bench/stimulus/pong", "mini/bench/stimulus/data"
VOCAB = Vocabulary(stimuli=frozenset({"lights_off", "broccoli", "water", "user"}))
SETUP_TIMEOUT = 15.0  # s: child start, session open, route establishment
RUN_TIMEOUT = 30.0  # s: one measurement
IDLE_TIMEOUT = 2.0  # s without a message after the first: the rest was lost
_SPAWN = mp.get_context("spawn")
P50_TARGET = 1.5  # minibus/raw ping-pong p50 (issue 11)
THROUGHPUT_TARGET = 0.25  # minibus/raw one-way throughput (issue 11)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def message(step: int) -> Stimulus:
    return Stimulus(name="lights_off", present=True, t=12.5, step=step)


def settings_for(topology: str, side: str, port: int) -> BusSettings:
    """``side``: ``near`` (this process) or ``far`` (the child)."""
    ep = f"tcp/127.0.0.1:{port}"
    if topology == "peer":
        if side == "far":
            return BusSettings(mode="peer", listen=[ep])
        return BusSettings(mode="peer", connect=[ep])
    return BusSettings(mode="client", connect=[ep])


def matched(pub: zenoh.Publisher) -> bool:
    status = pub.matching_status
    return bool(getattr(status, "matching", status))


def wait_matched(session: zenoh.Session, key: str, timeout: float = SETUP_TIMEOUT) -> None:
    """Block until a subscriber on ``key`` is known to ``session`` (the route exists)."""
    probe = session.declare_publisher(key)
    try:
        deadline = time.monotonic() + timeout
        while not matched(probe):
            if time.monotonic() > deadline:
                raise TimeoutError(f"no subscriber on {key} after {timeout:g} s")
            time.sleep(0.01)
    finally:
        probe.undeclare()


# -- the far side (child process) -------------------------------------------------------


def idle(last_ns: int) -> bool:
    """Messages began to arrive, then stopped for IDLE_TIMEOUT: the rest was lost."""
    return bool(last_ns) and time.perf_counter_ns() - last_ns > IDLE_TIMEOUT * 1e9


def far_main(kind: str, test: str, settings: dict, messages: int, conn) -> None:
    """Ponger or receiver; reports ``("ready",)`` then its result, closes its session."""
    configure("error")
    session = open_session(BusSettings(**settings))
    try:
        if kind == "raw":
            result = far_raw(session, test, messages, conn)
        else:
            result = asyncio.run(far_minibus(session, test, messages, conn))
        conn.send(("result", result))
    except Exception as exc:  # noqa: BLE001 - report, never hang the parent
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
    finally:
        session.close()
        conn.close()


def far_raw(session: zenoh.Session, test: str, messages: int, conn) -> dict:
    if test == "pingpong" or test.startswith("relay:"):
        # pingpong: echo PING on PONG; "relay:SRC>DST": pass SRC on to DST (a hop of a chain)
        src, dst = (PING, PONG) if test == "pingpong" else test.split(":", 1)[1].split(">", 1)
        pong = session.declare_publisher(dst)
        sub = session.declare_subscriber(src, lambda s: pong.put(s.payload.to_bytes()))
        conn.send(("ready",))
        conn.poll(RUN_TIMEOUT + SETUP_TIMEOUT) and conn.recv()  # "stop"
        sub.undeclare()
        pong.undeclare()
        return {}
    state = {"n": 0, "last": 0, "order_ok": True, "prev": None}
    done = threading.Event()

    def on_data(sample: zenoh.Sample) -> None:
        state["n"] += 1
        state["last"] = time.perf_counter_ns()
        if state["n"] >= messages:
            done.set()

    sub = session.declare_subscriber(DATA, on_data)
    conn.send(("ready",))
    deadline = time.monotonic() + RUN_TIMEOUT
    while not done.wait(0.1) and time.monotonic() < deadline and not idle(state["last"]):
        pass
    last = state["last"] or time.perf_counter_ns()
    sub.undeclare()
    return {"received": state["n"], "last_ns": last, "dropped": 0, "rejected": 0}


async def far_minibus(session: zenoh.Session, test: str, messages: int, conn) -> dict:
    bus = Bus(session, "bench", VOCAB)
    await bus.start()
    try:
        if test == "pingpong":
            bus.subscribe(PING, Stimulus, lambda msg: bus.publish(PONG, msg), policy=Policy.FIFO)
            conn.send(("ready",))
            await asyncio.to_thread(conn.poll, RUN_TIMEOUT + SETUP_TIMEOUT)
            return {"rejected": bus.stats.rejected, "dropped": bus.stats.dropped}
        state = {"n": 0, "last": 0, "order_ok": True, "prev": -1}
        done = asyncio.Event()

        def on_data(msg: Stimulus) -> None:
            if msg.step <= state["prev"]:
                state["order_ok"] = False
            state["prev"] = msg.step
            state["n"] += 1
            state["last"] = time.perf_counter_ns()
            if state["n"] >= messages:
                done.set()

        bus.subscribe(DATA, Stimulus, on_data, policy=Policy.FIFO, maxsize=messages + 16)
        conn.send(("ready",))
        deadline = time.monotonic() + RUN_TIMEOUT
        while time.monotonic() < deadline and not idle(state["last"]):
            try:
                await asyncio.wait_for(done.wait(), 0.1)
                break
            except asyncio.TimeoutError:
                pass
        last = state["last"] or time.perf_counter_ns()
        return {"received": state["n"], "last_ns": last, "order_ok": state["order_ok"],
                "dropped": bus.stats.dropped, "rejected": bus.stats.rejected}
    finally:
        await bus.close()


class Far:
    """The child process of one measurement."""

    def __init__(self, kind: str, test: str, settings: BusSettings, messages: int) -> None:
        self.conn, child = _SPAWN.Pipe()
        self.proc = _SPAWN.Process(target=far_main, args=(kind, test, settings.model_dump(), messages, child),
                                   daemon=True)
        self.proc.start()
        child.close()
        self._expect("ready", SETUP_TIMEOUT)

    def _expect(self, what: str, timeout: float) -> Any:
        if not self.conn.poll(timeout):
            raise TimeoutError(f"child: no {what!r} after {timeout:g} s")
        reply = self.conn.recv()
        if reply[0] == "error":
            raise RuntimeError(f"child failed: {reply[1]}")
        if reply[0] != what:
            raise RuntimeError(f"child: expected {what!r}, got {reply!r}")
        return reply[1] if len(reply) > 1 else None

    def finish(self, timeout: float = RUN_TIMEOUT + 5) -> dict:
        try:
            self.conn.send(("stop",))
        except OSError:
            pass
        try:
            return self._expect("result", timeout)
        finally:
            self.proc.join(5)
            if self.proc.is_alive():
                self.proc.kill()
                self.proc.join(2)
            self.conn.close()


# -- the near side (this process) -------------------------------------------------------


def percentile(values: list[int], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))] / 1000.0  # ns -> us


def near_raw_pingpong(session: zenoh.Session, rounds: int, warmup: int) -> list[int]:
    payloads = [message(i).model_dump_json().encode() for i in range(warmup + rounds + 1)]
    expected = [b""]
    got = threading.Event()

    def on_pong(sample: zenoh.Sample) -> None:
        if sample.payload.to_bytes() == expected[0]:
            got.set()

    sub = session.declare_subscriber(PONG, on_pong)
    ping = session.declare_publisher(PING)
    try:
        # first contact: both routes (ping -> far, pong -> here) exist once one pong is back
        expected[0] = payloads[0]
        deadline = time.monotonic() + SETUP_TIMEOUT
        while True:
            ping.put(payloads[0])
            if got.wait(0.05):
                break
            if time.monotonic() > deadline:
                raise TimeoutError("raw ping-pong: no first pong")
        rtts = []
        for i in range(1, warmup + rounds + 1):
            got.clear()
            expected[0] = payloads[i]
            t0 = time.perf_counter_ns()
            ping.put(payloads[i])
            if not got.wait(5.0):
                raise TimeoutError(f"raw ping-pong: round {i} lost")
            if i > warmup:
                rtts.append(time.perf_counter_ns() - t0)
        return rtts
    finally:
        ping.undeclare()
        sub.undeclare()


async def near_minibus_pingpong(session: zenoh.Session, rounds: int, warmup: int) -> list[int]:
    bus = Bus(session, "bench", VOCAB)
    await bus.start()
    loop = asyncio.get_running_loop()
    state: dict[str, Any] = {"step": -1, "fut": None}

    def on_pong(msg: Stimulus) -> None:
        fut = state["fut"]
        if msg.step == state["step"] and fut is not None and not fut.done():
            fut.set_result(None)

    bus.subscribe(PONG, Stimulus, on_pong, policy=Policy.FIFO)
    try:
        msgs = [message(i) for i in range(warmup + rounds + 1)]
        async with asyncio.timeout(SETUP_TIMEOUT):
            state["step"] = 0
            while True:
                state["fut"] = loop.create_future()
                bus.publish(PING, msgs[0])
                done, _ = await asyncio.wait([state["fut"]], timeout=0.05)
                if done:
                    break
        rtts = []
        async with asyncio.timeout(RUN_TIMEOUT):
            for i in range(1, warmup + rounds + 1):
                state["step"] = i
                fut = state["fut"] = loop.create_future()
                t0 = time.perf_counter_ns()
                bus.publish(PING, msgs[i])
                await fut
                if i > warmup:
                    rtts.append(time.perf_counter_ns() - t0)
        return rtts
    finally:
        await bus.close()


def near_raw_blast(session: zenoh.Session, messages: int) -> int:
    payloads = [message(i).model_dump_json().encode() for i in range(messages)]
    pub = session.declare_publisher(DATA)
    try:
        t0 = time.perf_counter_ns()
        for p in payloads:
            pub.put(p)
        return t0
    finally:
        pub.undeclare()


async def near_minibus_blast(session: zenoh.Session, messages: int) -> int:
    bus = Bus(session, "bench", VOCAB)
    await bus.start()
    try:
        msgs = [message(i) for i in range(messages)]
        t0 = time.perf_counter_ns()
        for m in msgs:
            bus.publish(DATA, m)
        return t0
    finally:
        await bus.close()


def run_case(kind: str, topology: str, rounds: int, warmup: int, messages: int) -> dict:
    port = free_port()
    router = None
    if topology == "router":
        router = open_session(BusSettings(mode="embedded", endpoint=f"tcp/127.0.0.1:{port}"), "router")
    result: dict[str, Any] = {"kind": kind, "topology": topology}
    try:
        # ping-pong
        far = Far(kind, "pingpong", settings_for(topology, "far", port), messages)
        session = open_session(settings_for(topology, "near", port))
        try:
            if kind == "raw":
                rtts = near_raw_pingpong(session, rounds, warmup)
            else:
                rtts = asyncio.run(near_minibus_pingpong(session, rounds, warmup))
        finally:
            session.close()
            far_stats = far.finish()
        result.update(rounds=len(rtts), p50_us=percentile(rtts, 0.50), p99_us=percentile(rtts, 0.99),
                      mean_us=statistics.fmean(rtts) / 1000.0,
                      pingpong_rejected=far_stats.get("rejected", 0), pingpong_dropped=far_stats.get("dropped", 0))
        # throughput
        far = Far(kind, "throughput", settings_for(topology, "far", port), messages)
        session = open_session(settings_for(topology, "near", port))
        try:
            wait_matched(session, DATA)
            if kind == "raw":
                t0 = near_raw_blast(session, messages)
            else:
                t0 = asyncio.run(near_minibus_blast(session, messages))
            got = far.finish()
        finally:
            session.close()
        elapsed = (got["last_ns"] - t0) / 1e9
        result.update(messages=messages, received=got["received"], elapsed_s=elapsed,
                      msgs_per_s=got["received"] / elapsed if elapsed > 0 else 0.0,
                      lost=messages - got["received"], dropped=got.get("dropped", 0),
                      rejected=got.get("rejected", 0), order_ok=got.get("order_ok", True))
    finally:
        if router is not None:
            router.close()
    return result


def machine() -> dict:
    cpu = "unknown"
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    from importlib.metadata import version
    return {"nproc": os.cpu_count(), "cpu": cpu, "python": platform.python_version(),
            "zenoh": version("eclipse-zenoh"), "pydantic": version("pydantic"),
            "platform": platform.platform()}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=2000, help="measured ping-pong round trips (default 2000)")
    p.add_argument("--warmup", type=int, default=200, help="ping-pong warm-up round trips (default 200)")
    p.add_argument("--messages", type=int, default=20000, help="messages of the throughput test (default 20000)")
    p.add_argument("--json", metavar="PATH", default=None, help="also write the results as JSON")
    args = p.parse_args(argv)
    if args.rounds < 1 or args.messages < 1 or args.warmup < 0:
        p.error("--rounds and --messages must be positive, --warmup non-negative")
    configure("error")
    started = time.monotonic()
    results = {}
    for topology in ("peer", "router"):
        for kind in ("raw", "minibus"):
            print(f"running {kind} / {topology} ...", file=sys.stderr, flush=True)
            results[(kind, topology)] = run_case(kind, topology, args.rounds, args.warmup, args.messages)

    info = machine()
    print(f"\nmachine: {info['nproc']} cpus, {info['cpu']}, Python {info['python']}, "
          f"zenoh {info['zenoh']}, pydantic {info['pydantic']}")
    print(f"ping-pong: {args.rounds} rounds after {args.warmup} warm-up; throughput: {args.messages} messages\n")
    head = f"{'case':<18}{'p50 us':>9}{'p99 us':>9}{'msgs/s':>11}{'lost':>6}{'dropped':>8}{'rejected':>9}"
    print(head)
    print("-" * len(head))
    for (kind, topology), r in results.items():
        print(f"{kind + ' / ' + topology:<18}{r['p50_us']:>9.1f}{r['p99_us']:>9.1f}{r['msgs_per_s']:>11,.0f}"
              f"{r['lost']:>6}{r['dropped']:>8}{r['rejected']:>9}")
    print()
    ratios = {}
    ok = True
    for topology in ("peer", "router"):
        raw, mb = results[("raw", topology)], results[("minibus", topology)]
        lat, thr = mb["p50_us"] / raw["p50_us"], mb["msgs_per_s"] / raw["msgs_per_s"]
        ratios[topology] = {"p50_ratio": lat, "throughput_ratio": thr}
        verdict_lat = "ok" if lat <= P50_TARGET else "MISSED"
        verdict_thr = "ok" if thr >= THROUGHPUT_TARGET else "MISSED"
        ok &= lat <= P50_TARGET and thr >= THROUGHPUT_TARGET
        print(f"minibus/raw {topology:<7} p50 x{lat:.2f} (target <= {P50_TARGET:g}: {verdict_lat})   "
              f"throughput x{thr:.2f} (target >= {THROUGHPUT_TARGET:g}: {verdict_thr})")
    print(f"\ntotal {time.monotonic() - started:.1f} s")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"machine": info, "args": vars(args),
                       "results": [dict(r) for r in results.values()], "ratios": ratios}, fh, indent=2)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
