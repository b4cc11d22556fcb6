"""Bus benchmark: raw zenoh-python against the typed minibus layer, peer-to-peer and routed.

    python benchmarks/bus.py [--rounds 2000] [--blocks 10] [--messages 20000] [--runs 3] [--json results.json]

Small messages (a ``Stimulus``, about 70 bytes of JSON) through raw zenoh-python
(plain callbacks, pre-encoded bytes) and through minibus ``Bus`` objects (pydantic
serialisation, validation with the robot's vocabulary, the mailbox's hand-over), each
peer-to-peer and through a router-mode session. Ping-pong latency: raw and minibus
alternate in ``--blocks`` blocks on the same sessions, the p50 ratio is the median of the
blocks' ratios. One-way throughput of raw, ``minibus`` (ordered) and ``minibus stream``,
``--runs`` times in turn, with the CPU a delivered message costs both processes. The
pinger/publisher (and the router) run here, the ponger/receiver in a ``spawn``ed child;
loopback, free ports, no scouting, every wait bounded. Exit status 1 when a target is
missed. benchmarks/README.md has the targets and the latest figures.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import multiprocessing as mp
import os
import platform
import statistics
import sys
import threading
import time
from typing import Any

import zenoh

from minibus.bus import Bus, BusSettings, Policy, open_session
from minibus.bus.schemas import Stimulus, Vocabulary
from minibus.log import configure
from minibus.run.endpoints import free_port

try:
    from minibus.run.loop import run as run_loop  # the loop minibus runs on (uvloop where installed)
except ImportError:  # a tree from before minibus.run.loop (a baseline)
    run_loop = asyncio.run

PING, PONG, DATA = "mini/bench/stimulus/ping", "mini/bench/stimulus/pong", "mini/bench/stimulus/data"
MPING, MPONG = "mini/bench/stimulus/mping", "mini/bench/stimulus/mpong"  # the minibus ping-pong beside the raw one
VOCAB = Vocabulary(stimuli=frozenset({"lights_off", "broccoli", "water", "user"}))
SETUP_TIMEOUT = 15.0  # s: child start, session open, route establishment
RUN_TIMEOUT = 30.0  # s: one measurement
IDLE_TIMEOUT = 2.0  # s without a message after the first: the rest was lost
_SPAWN = mp.get_context("spawn")
P50_TARGET = 1.5  # minibus/raw ping-pong p50, peer and router (benchmarks/README.md)
THROUGHPUT_TARGET = 0.25  # minibus/raw one-way ordered throughput, peer and router (benchmarks/README.md)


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
            result = run_loop(far_minibus(session, kind, test, messages, conn))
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
    cpu0 = time.process_time()
    conn.send(("ready",))
    deadline = time.monotonic() + RUN_TIMEOUT
    while not done.wait(0.1) and time.monotonic() < deadline and not idle(state["last"]):
        pass
    cpu = time.process_time() - cpu0
    last = state["last"] or time.perf_counter_ns()
    sub.undeclare()
    return {"received": state["n"], "last_ns": last, "dropped": 0, "rejected": 0, "cpu_s": cpu}


async def far_minibus(session: zenoh.Session, kind: str, test: str, messages: int, conn) -> dict:
    """``kind``: ``minibus`` (an ordered subscription), ``stream`` (``stream=True``) or
    ``both`` (ping-pong only: the minibus ponger and, on the same session, the raw one)."""
    bus = Bus(session, "bench", VOCAB)
    await bus.start()
    raw = []
    try:
        if test == "pingpong":
            if kind == "both":  # raw: as far_raw's ponger (zenoh-python's default callback)
                pong = session.declare_publisher(PONG)
                raw = [session.declare_subscriber(PING, lambda s: pong.put(s.payload.to_bytes())), pong]
            bus.subscribe(MPING, Stimulus, lambda msg: bus.publish(MPONG, msg), policy=Policy.FIFO)
            conn.send(("ready",))
            await asyncio.to_thread(conn.poll, RUN_TIMEOUT * 4 + SETUP_TIMEOUT)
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

        bus.subscribe(
            DATA,
            Stimulus,
            on_data,
            policy=Policy.FIFO,
            maxsize=messages + 16,
            **({"stream": True} if kind == "stream" else {}),
        )  # a tree without streams runs the rest
        cpu0 = time.process_time()
        conn.send(("ready",))
        deadline = time.monotonic() + RUN_TIMEOUT
        while time.monotonic() < deadline and not idle(state["last"]):
            try:
                await asyncio.wait_for(done.wait(), 0.1)
                break
            except TimeoutError:
                pass
        cpu = time.process_time() - cpu0
        last = state["last"] or time.perf_counter_ns()
        return {
            "received": state["n"],
            "last_ns": last,
            "order_ok": state["order_ok"],
            "dropped": bus.stats.dropped,
            "rejected": bus.stats.rejected,
            "cpu_s": cpu,
        }
    finally:
        for entity in raw:
            entity.undeclare()
        await bus.close()


def expect(conn, what: str, timeout: float, who: str = "child") -> Any:
    """The child's next message on ``conn``, which must be ``(what, ...)``: its one field,
    its fields, or ``None``; a timeout, the child's ``("error", text)`` or anything else raises."""
    if not conn.poll(timeout):
        raise TimeoutError(f"{who}: no {what!r} after {timeout:g} s")
    reply = conn.recv()
    if reply[0] == "error":
        raise RuntimeError(f"{who} failed: {reply[1]}")
    if reply[0] != what:
        raise RuntimeError(f"{who}: expected {what!r}, got {reply!r}")
    return reply[1] if len(reply) == 2 else reply[1:] if len(reply) > 2 else None


def reap(proc, conn=None) -> None:
    """End a child of a measurement: wait for it (bounded), else kill it; close its pipe."""
    proc.join(5)
    if proc.is_alive():
        proc.kill()
        proc.join(2)
    if conn is not None:
        conn.close()


class Far:
    """The child process of one measurement."""

    def __init__(self, kind: str, test: str, settings: BusSettings, messages: int) -> None:
        self.conn, child = _SPAWN.Pipe()
        self.proc = _SPAWN.Process(
            target=far_main, args=(kind, test, settings.model_dump(), messages, child), daemon=True
        )
        self.proc.start()
        child.close()
        self._expect("ready", SETUP_TIMEOUT)

    def _expect(self, what: str, timeout: float) -> Any:
        return expect(self.conn, what, timeout)

    def finish(self, timeout: float = RUN_TIMEOUT + 5) -> dict:
        try:
            self.conn.send(("stop",))
        except OSError:
            pass
        try:
            return self._expect("result", timeout)
        finally:
            reap(self.proc, self.conn)


# -- the near side (this process) -------------------------------------------------------


def percentile(values: list[int], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))] / 1000.0  # ns -> us


class RawPinger:
    """The raw side of a ping-pong: pre-encoded bytes, a plain callback, ``threading.Event``."""

    def __init__(self, session: zenoh.Session, rounds: int, ping: str = PING, pong: str = PONG) -> None:
        self.payloads = [message(i).model_dump_json().encode() for i in range(rounds + 1)]
        self.expected = [b""]
        self.got = threading.Event()
        self.next = 1

        def on_pong(sample: zenoh.Sample) -> None:
            if sample.payload.to_bytes() == self.expected[0]:
                self.got.set()

        self.sub = session.declare_subscriber(pong, on_pong)
        self.ping = session.declare_publisher(ping)

    def contact(self) -> None:
        """First contact: both routes (ping -> far, pong -> here) exist once one pong is back."""
        self.expected[0] = self.payloads[0]
        deadline = time.monotonic() + SETUP_TIMEOUT
        while True:
            self.ping.put(self.payloads[0])
            if self.got.wait(0.05):
                return
            if time.monotonic() > deadline:
                raise TimeoutError("raw ping-pong: no first pong")

    def block(self, rounds: int) -> list[int]:
        rtts = []
        for _ in range(rounds):
            i, self.next = self.next, self.next + 1
            self.got.clear()
            self.expected[0] = self.payloads[i]
            t0 = time.perf_counter_ns()
            self.ping.put(self.payloads[i])
            if not self.got.wait(5.0):
                raise TimeoutError(f"raw ping-pong: round {i} lost")
            rtts.append(time.perf_counter_ns() - t0)
        return rtts

    def close(self) -> None:
        self.ping.undeclare()
        self.sub.undeclare()


def near_raw_pingpong(session: zenoh.Session, rounds: int, warmup: int) -> list[int]:
    """``rounds`` raw round trips after ``warmup`` (the far side: ``Far("raw", "pingpong")``)."""
    pinger = RawPinger(session, warmup + rounds)
    try:
        pinger.contact()
        pinger.block(warmup)
        return pinger.block(rounds)
    finally:
        pinger.close()


class MinibusPinger:
    """The minibus side of a ping-pong: a ``Bus`` publishes, a FIFO subscription validates."""

    def __init__(self, bus: Bus, rounds: int, ping: str = MPING, pong: str = MPONG) -> None:
        self.bus, self.ping = bus, ping
        self.msgs = [message(i) for i in range(rounds + 1)]
        self.loop = asyncio.get_running_loop()
        self.step, self.fut = -1, None
        self.next = 1

        def on_pong(msg: Stimulus) -> None:
            fut = self.fut
            if msg.step == self.step and fut is not None and not fut.done():
                fut.set_result(None)

        bus.subscribe(pong, Stimulus, on_pong, policy=Policy.FIFO)

    async def contact(self) -> None:
        async with asyncio.timeout(SETUP_TIMEOUT):
            self.step = 0
            while True:
                self.fut = self.loop.create_future()
                self.bus.publish(self.ping, self.msgs[0])
                done, _ = await asyncio.wait([self.fut], timeout=0.05)
                if done:
                    return

    async def block(self, rounds: int) -> list[int]:
        rtts = []
        async with asyncio.timeout(RUN_TIMEOUT):
            for _ in range(rounds):
                i, self.next = self.next, self.next + 1
                self.step = i
                fut = self.fut = self.loop.create_future()
                t0 = time.perf_counter_ns()
                self.bus.publish(self.ping, self.msgs[i])
                await fut
                rtts.append(time.perf_counter_ns() - t0)
        return rtts


async def near_interleaved_pingpong(
    session: zenoh.Session, blocks: int, block_rounds: int, warmup: int
) -> tuple[list[list[int]], list[list[int]]]:
    """Raw and minibus ping-pong on the same session and the same far child, interleaved
    (warm-up of both, then ``blocks`` times: a raw block, a minibus block, each of
    ``block_rounds`` round trips): both see the same load. Returns the blocks' RTTs."""
    raw = RawPinger(session, warmup + blocks * block_rounds)
    bus = Bus(session, "bench", VOCAB)
    await bus.start()
    raw_blocks: list[list[int]] = []
    mb_blocks: list[list[int]] = []
    try:
        mb = MinibusPinger(bus, warmup + blocks * block_rounds)
        raw.contact()
        await mb.contact()
        raw.block(warmup)
        await mb.block(warmup)
        for _ in range(blocks):
            raw_blocks.append(raw.block(block_rounds))  # the loop waits meanwhile: nothing else runs
            mb_blocks.append(await mb.block(block_rounds))
        return raw_blocks, mb_blocks
    finally:
        raw.close()
        await bus.close()


def near_raw_blast(session: zenoh.Session, messages: int, cpu0: list | None = None) -> int:
    """The time of the first put; ``cpu0`` gets this process's CPU time then (the
    messages are built before)."""
    payloads = [message(i).model_dump_json().encode() for i in range(messages)]
    pub = session.declare_publisher(DATA)
    try:
        if cpu0 is not None:
            cpu0.append(time.process_time())
        t0 = time.perf_counter_ns()
        for p in payloads:
            pub.put(p)
        return t0
    finally:
        pub.undeclare()


async def near_minibus_blast(session: zenoh.Session, messages: int, cpu0: list | None = None) -> tuple[int, int]:
    """``(t0, t_sent)``: before the first publish, and once the bus's sender thread has put
    the last one (``close`` flushes it): the publisher's own rate, a ceiling of the case.
    ``cpu0`` gets this process's CPU time at ``t0`` (the messages are built before)."""
    bus = Bus(session, "bench", VOCAB)
    await bus.start()
    msgs = [message(i) for i in range(messages)]
    if cpu0 is not None:
        cpu0.append(time.process_time())
    t0 = time.perf_counter_ns()
    try:
        for m in msgs:
            bus.publish(DATA, m)
    finally:
        await bus.close()
    return t0, time.perf_counter_ns()


#: the throughput cases: who receives (the far child's kind), who publishes
THROUGHPUT = {"raw": "raw", "minibus": "minibus", "minibus stream": "stream"}


def throughput_once(case: str, topology: str, port: int, messages: int) -> dict:
    far = Far(THROUGHPUT[case], "throughput", settings_for(topology, "far", port), messages)
    session = open_session(settings_for(topology, "near", port))
    try:
        wait_matched(session, DATA)
        cpu0: list = []  # this process's CPU time at the first put: the publisher's and, in router mode, the router's
        if case == "raw":
            t0 = near_raw_blast(session, messages, cpu0)
            t_sent = time.perf_counter_ns()
        else:
            t0, t_sent = run_loop(near_minibus_blast(session, messages, cpu0))
        got = far.finish()
        near_cpu = time.process_time() - cpu0[0]
    finally:
        session.close()
    elapsed = (got["last_ns"] - t0) / 1e9
    received = max(1, got["received"])
    return {
        "received": got["received"],
        "elapsed_s": elapsed,
        "msgs_per_s": got["received"] / elapsed if elapsed > 0 else 0.0,
        "sent_per_s": messages / ((t_sent - t0) / 1e9),
        "lost": messages - got["received"],
        "dropped": got.get("dropped", 0),
        "rejected": got.get("rejected", 0),
        "order_ok": got.get("order_ok", True),
        # CPU µs a delivered message: this process's (publisher + router) and the receiver's
        "near_cpu_us": 1e6 * near_cpu / received,
        "far_cpu_us": 1e6 * got.get("cpu_s", 0.0) / received,
    }


def run_topology(
    topology: str,
    rounds: int,
    blocks: int,
    warmup: int,
    messages: int,
    runs: int,
    cases: tuple[str, ...] = tuple(THROUGHPUT),
) -> dict:
    """Every case of one topology on one router (or one listening child): the interleaved
    ping-pong, then ``runs`` rounds of the three throughput cases, one after the other."""
    port = free_port()
    router = None
    if topology == "router":
        router = open_session(BusSettings(mode="embedded", endpoint=f"tcp/127.0.0.1:{port}"), "router")
    out: dict[str, Any] = {}
    try:
        block_rounds = max(1, rounds // blocks)
        far = Far("both", "pingpong", settings_for(topology, "far", port), messages)
        session = open_session(settings_for(topology, "near", port))
        try:
            raw_blocks, mb_blocks = run_loop(near_interleaved_pingpong(session, blocks, block_rounds, warmup))
        finally:
            session.close()
            far_stats = far.finish()
        block_ratios = [percentile(m, 0.5) / percentile(r, 0.5) for r, m in zip(raw_blocks, mb_blocks)]
        for kind, rtt_blocks in (("raw", raw_blocks), ("minibus", mb_blocks)):
            rtts = [x for b in rtt_blocks for x in b]
            out[kind] = {
                "kind": kind,
                "topology": topology,
                "rounds": len(rtts),
                "blocks": blocks,
                "p50_us": percentile(rtts, 0.50),
                "p99_us": percentile(rtts, 0.99),
                "mean_us": statistics.fmean(rtts) / 1000.0,
                "block_p50_us": [percentile(b, 0.5) for b in rtt_blocks],
            }
        out["minibus"].update(
            block_ratios=block_ratios,
            p50_ratio=statistics.median(block_ratios),
            pingpong_rejected=far_stats.get("rejected", 0),
            pingpong_dropped=far_stats.get("dropped", 0),
        )
        if "minibus stream" in cases:
            out["minibus stream"] = {"kind": "minibus stream", "topology": topology}
        per_run: dict[str, list[dict]] = {case: [] for case in cases}
        for _ in range(runs):
            for case in cases:  # raw, ordered, stream, raw, ordered, stream, ...
                per_run[case].append(throughput_once(case, topology, port, messages))
        for case, results in per_run.items():
            rates = [r["msgs_per_s"] for r in results]
            out[case].update(
                messages=messages,
                runs=runs,
                msgs_per_s=statistics.median(rates),
                run_msgs_per_s=rates,
                sent_per_s=statistics.median(r["sent_per_s"] for r in results),
                received=sum(r["received"] for r in results),
                lost=sum(r["lost"] for r in results),
                dropped=sum(r["dropped"] for r in results),
                rejected=sum(r["rejected"] for r in results),
                order_ok=all(r["order_ok"] for r in results),
                near_cpu_us=statistics.median(r["near_cpu_us"] for r in results),
                far_cpu_us=statistics.median(r["far_cpu_us"] for r in results),
            )
        for case in cases[1:]:
            ratios = [
                m["msgs_per_s"] / r["msgs_per_s"] if r["msgs_per_s"] else 0.0
                for r, m in zip(per_run["raw"], per_run[case])
            ]
            out[case]["throughput_ratio"] = statistics.median(ratios)
            out[case]["run_throughput_ratios"] = ratios
    finally:
        if router is not None:
            router.close()
    return out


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

    return {
        "nproc": os.cpu_count(),
        "cpu": cpu,
        "python": platform.python_version(),
        "zenoh": version("eclipse-zenoh"),
        "pydantic": version("pydantic"),
        "platform": platform.platform(),
    }


def load_average() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "unknown"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--rounds", type=int, default=2000, help="measured ping-pong round trips of each kind (default 2000)"
    )
    p.add_argument(
        "--blocks", type=int, default=10, help="raw and minibus ping-pong alternate in this many blocks (default 10)"
    )
    p.add_argument("--warmup", type=int, default=200, help="ping-pong warm-up round trips (default 200)")
    p.add_argument("--messages", type=int, default=20000, help="messages of each throughput run (default 20000)")
    p.add_argument("--runs", type=int, default=3, help="throughput runs of each case, interleaved (default 3)")
    p.add_argument("--json", metavar="PATH", default=None, help="also write the results as JSON")
    p.add_argument(
        "--no-stream",
        action="store_true",
        help="leave out the minibus stream case (a source tree without stream subscriptions)",
    )
    args = p.parse_args(argv)
    cases = tuple(c for c in THROUGHPUT if not (args.no_stream and c == "minibus stream"))
    if args.rounds < 1 or args.messages < 1 or args.warmup < 0 or args.blocks < 1 or args.runs < 1:
        p.error("--rounds, --blocks, --runs and --messages must be positive, --warmup non-negative")
    configure("error")
    started = time.monotonic()
    load_before = load_average()
    results: dict[tuple[str, str], dict] = {}
    for topology in ("peer", "router"):
        print(
            f"running {topology}: ping-pong raw/minibus interleaved, then throughput "
            f"raw / minibus / minibus stream x{args.runs} ...",
            file=sys.stderr,
            flush=True,
        )
        for case, r in run_topology(
            topology, args.rounds, args.blocks, args.warmup, args.messages, args.runs, cases
        ).items():
            results[(case, topology)] = r

    info = machine()
    info["load_average"] = {"start": load_before, "end": load_average()}
    print(
        f"\nmachine: {info['nproc']} cpus, {info['cpu']}, Python {info['python']}, "
        f"zenoh {info['zenoh']}, pydantic {info['pydantic']}; load average {load_before} (start), "
        f"{info['load_average']['end']} (end)"
    )
    rounds = results[("raw", "router")]["rounds"]
    print(
        f"ping-pong: {rounds} rounds of each kind after {args.warmup} warm-up, raw and minibus alternating "
        f"in {args.blocks} blocks on the same sessions (p50/p99 pooled); throughput: {args.messages} messages, "
        f"median of {args.runs} interleaved runs"
    )
    print(
        "minibus = ordered subscription (the default: order kept across a bus's subscriptions); "
        "minibus stream = subscribe(stream=True) (own order only); both validate every message\n"
    )
    head = (
        f"{'case':<24}{'p50 us':>9}{'p99 us':>9}{'msgs/s':>11}{'lost':>6}{'dropped':>8}{'rejected':>9}"
        f"{'order':>7}{'sent/s':>11}{'cpu us':>8}{'ceiling':>10}"
    )
    print(head)
    print("-" * len(head))
    for (kind, topology), r in results.items():
        p50 = f"{r['p50_us']:>9.1f}{r['p99_us']:>9.1f}" if "p50_us" in r else f"{'-':>9}{'-':>9}"
        print(
            f"{kind + ' / ' + topology:<24}{p50}{r['msgs_per_s']:>11,.0f}"
            f"{r['lost']:>6}{r['dropped']:>8}{r['rejected']:>9}{'ok' if r['order_ok'] else 'LOST':>7}"
            f"{r['sent_per_s']:>11,.0f}"
            + (
                f"{r['near_cpu_us'] + r['far_cpu_us']:>8.1f}{info['nproc'] * 1e6 / (r['near_cpu_us'] + r['far_cpu_us']):>10,.0f}"
                if r.get("far_cpu_us")
                else ""
            )
        )
    print(
        "(sent/s: the publisher alone, first put to last put handed to Zenoh: Bus.publish and its sender "
        "thread for both minibus cases, a ceiling of their msgs/s; cpu us: CPU a delivered message of both "
        "processes (publisher and router, receiver), median of the runs; ceiling: the cores / cpu us, the "
        "msgs/s this machine could reach at that cost if nothing else ran)\n"
    )
    ratios = {}
    ok = True
    for topology in ("peer", "router"):
        mb, st = results[("minibus", topology)], results.get(("minibus stream", topology))
        lat, thr = mb["p50_ratio"], mb["throughput_ratio"]
        sthr = st["throughput_ratio"] if st else float("nan")
        ratios[topology] = {
            "p50_ratio": lat,
            "p50_block_ratios": mb["block_ratios"],
            "p50_pooled_ratio": mb["p50_us"] / results[("raw", topology)]["p50_us"],
            "throughput_ratio": thr,
            "stream_throughput_ratio": sthr,
        }
        verdict = lambda good: "ok" if good else "MISSED"  # noqa: E731
        ok &= lat <= P50_TARGET and thr >= THROUGHPUT_TARGET
        print(
            f"minibus/raw {topology:<7} p50 x{lat:.2f} (median of {len(mb['block_ratios'])} block ratios, "
            f"pooled x{ratios[topology]['p50_pooled_ratio']:.2f}; target <= {P50_TARGET:g}: "
            f"{verdict(lat <= P50_TARGET)})   throughput ordered x{thr:.2f} (target >= {THROUGHPUT_TARGET:g}: "
            f"{verdict(thr >= THROUGHPUT_TARGET)})"
            + (f", stream x{sthr:.2f} ({verdict(sthr >= THROUGHPUT_TARGET)})" if st else ", stream not run")
        )
    print(f"\ntotal {time.monotonic() - started:.1f} s")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(
                {"machine": info, "args": vars(args), "results": [dict(r) for r in results.values()], "ratios": ratios},
                fh,
                indent=2,
            )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
