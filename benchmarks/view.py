"""View benchmark: does a watched ``minibus view`` slow the robot? Side by side, in one run.

    python benchmarks/view.py [--rounds 2] [--trials 300] [--steps 300] [--json results.json]

Two conditions, alternated ``--rounds`` times: the robot alone, and with ``minibus view``
attached and a Foxglove WebSocket client (:class:`minibus.testing.wsclient.FoxgloveClient`)
subscribed to every channel it advertises. The robot's services connect to a router of
this process (``minibus up --connect``), so the view is attached before a ``--sim`` run
starts. Per condition and round: stimulus -> decision (``benchmarks/runtime.py``'s
trials) and ``--sim-runs`` runs of ``minibus up --sim --steps N`` (steps/s from
``clock_finished``). Targets: with the view, the p99 and the steps/s within 10 % of the
robot alone (medians over the rounds); exit status 1 when missed.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import statistics
import sys
import threading
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bus as busbench  # noqa: E402
import runtime as rt  # noqa: E402  benchmarks/runtime.py: trials, subprocesses, configs

from minibus.bus import BusSettings, open_session  # noqa: E402
from minibus.log import configure  # noqa: E402
from minibus.testing.wsclient import FoxgloveClient  # noqa: E402

try:
    from minibus.run.loop import run as run_loop  # the loop minibus runs on (uvloop where installed)
except ImportError:  # a tree from before minibus.run.loop (a baseline)
    run_loop = asyncio.run

TARGET = 0.10  # the view may cost at most 10 % (p99 up, steps/s down)


class ViewClient(threading.Thread):
    """A Foxglove client in its own thread and loop: subscribes to every channel advertised,
    counts what arrives, until :meth:`stop`."""

    def __init__(self, url: str) -> None:
        super().__init__(daemon=True, name="foxglove-client")
        self.url = url
        self.received = 0
        self.subscribed: set[str] = set()
        self.error: BaseException | None = None
        self.ready = threading.Event()
        self._halt = threading.Event()

    def run(self) -> None:
        try:
            run_loop(self._main())
        except BaseException as exc:  # noqa: BLE001 - reported by the main thread
            self.error = exc
            self.ready.set()

    async def _main(self) -> None:
        deadline = time.monotonic() + rt.STARTUP_TIMEOUT
        while True:
            try:
                client = FoxgloveClient(self.url)
                await client.__aenter__()
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                await asyncio.sleep(0.2)
        try:
            await client.wait_for_topics(["/dopamine/eat", "/decision"], timeout=rt.STARTUP_TIMEOUT)
            while not self._halt.is_set():
                new = sorted(set(client.channels) - self.subscribed)
                if new:
                    await client.subscribe(*new)
                    self.subscribed.update(new)
                    self.ready.set()
                try:
                    await client.next_message(timeout=0.1)
                    self.received += 1
                except TimeoutError:
                    pass
        finally:
            await client.__aexit__(None, None, None)

    def stop(self) -> None:
        self._halt.set()
        self.join(timeout=10)


class Condition:
    """The view (and its client) of one condition, attached to the router at ``endpoint``."""

    def __init__(self, procs: rt.Procs, name: str, endpoint: str, with_view: bool) -> None:
        self.procs, self.name, self.endpoint, self.with_view = procs, name, endpoint, with_view
        self.view = None
        self.client: ViewClient | None = None

    def __enter__(self) -> Condition:
        if self.with_view:
            port = busbench.free_port()
            self.view = self.procs.start(f"{self.name}-view", "view", "--connect", self.endpoint, "--port", str(port))
            self.client = ViewClient(f"ws://127.0.0.1:{port}")
            self.client.start()
            if not self.client.ready.wait(rt.STARTUP_TIMEOUT) or self.client.error:
                raise RuntimeError(
                    f"the view's client did not subscribe: {self.client.error!r} (see {self.view.err_path})"
                )
        return self

    def __exit__(self, *exc) -> None:
        if self.client is not None:
            self.client.stop()
        if self.view is not None:
            self.procs.stop(self.view)

    def stats(self) -> dict[str, Any]:
        if self.client is None:
            return {}
        return {"view_messages_received": self.client.received, "view_channels": len(self.client.subscribed)}


def config_for(endpoint: str, latency: bool) -> dict:
    raw = rt.robot_config(0, latency=latency)
    raw["bus"] = {**raw.get("bus", {}), "mode": "client", "connect": [endpoint]}
    return raw


def latency_run(procs: rt.Procs, tmp: Path, model: Path, endpoint: str, tag: str, args) -> dict[str, Any]:
    with rt.latency_robot(
        procs, tmp, model, tick=1.0, tag=f"{tag}-latency", raw=config_for(endpoint, latency=True), endpoint=endpoint
    ) as robot:
        return rt.latency_trials(
            robot.session,
            robot.keys,
            robot.watcher,
            args.trials,
            args.warmup,
            1.0,
            args.trial_timeout,
            args.gap,
            args.budget,
        )


def sim_run(procs: rt.Procs, tmp: Path, endpoint: str, tag: str, args) -> dict[str, Any]:
    cfg = rt.write_config(tmp, f"{tag}-sim.yaml", config_for(endpoint, latency=False))
    proc, wall = procs.run(
        f"{tag}-sim",
        "up",
        "--config",
        str(cfg),
        "--sim",
        "--steps",
        str(args.steps),
        "--seed",
        "0",
        "--log-level",
        "info",
        timeout=180,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"sim run {tag} exited with {proc.returncode} (see {proc.err_path})")
    fin = [e for e in rt.json_events(proc.err_path.read_text()) if e.get("event") == "clock_finished"]
    if not fin:
        raise RuntimeError(f"sim run {tag}: no clock_finished line (see {proc.err_path})")
    return {
        "steps": fin[-1]["steps"],
        "seconds": fin[-1]["seconds"],
        "steps_per_s": fin[-1]["steps"] / fin[-1]["seconds"],
        "wall_s": wall,
    }


def measure(procs: rt.Procs, tmp: Path, model: Path, args) -> dict[str, list[dict]]:
    results: dict[str, list[dict]] = {"without": [], "with": []}
    for rnd in range(args.rounds):
        for name in ("without", "with"):
            tag = f"r{rnd}-{name}"
            endpoint = f"tcp/127.0.0.1:{busbench.free_port()}"
            router = open_session(BusSettings(mode="embedded", endpoint=endpoint), "router")
            try:
                with Condition(procs, tag, endpoint, name == "with") as cond:
                    lat = latency_run(procs, tmp, model, endpoint, tag, args)
                    sims = [sim_run(procs, tmp, endpoint, f"{tag}-{i}", args) for i in range(args.sim_runs)]
                    row = {
                        "round": rnd,
                        "onset": lat["onset"],
                        "offset": lat["offset"],
                        "counts": lat["counts"],
                        "sims": sims,
                        **cond.stats(),
                    }
            finally:
                router.close()
            results[name].append(row)
            sps = statistics.median(s["steps_per_s"] for s in sims)
            print(
                f"  round {rnd + 1}/{args.rounds} {name:7s} view: onset p50 {rt.fmt(lat['onset']['p50_ms'], '.3f')} "
                f"p99 {rt.fmt(lat['onset']['p99_ms'], '.3f')} ms (n {lat['onset']['n']}), --sim {sps:.1f} steps/s"
                + (
                    f", client got {row['view_messages_received']} messages on {row['view_channels']} channels"
                    if name == "with"
                    else ""
                ),
                file=sys.stderr,
                flush=True,
            )
    return results


def report(info: dict, args, results: dict[str, list[dict]], total: float) -> dict[str, Any]:
    def med(name: str, f) -> float | None:
        vals = [v for v in (f(r) for r in results[name]) if v is not None]
        return statistics.median(vals) if vals else None

    rows = {}
    for name in ("without", "with"):
        rows[name] = {
            "onset_p50_ms": med(name, lambda r: r["onset"]["p50_ms"]),
            "onset_p99_ms": med(name, lambda r: r["onset"]["p99_ms"]),
            "offset_p99_ms": med(name, lambda r: r["offset"]["p99_ms"]),
            "steps_per_s": med(name, lambda r: statistics.median(s["steps_per_s"] for s in r["sims"])),
        }
    p99_ratio = rows["with"]["onset_p99_ms"] / rows["without"]["onset_p99_ms"]
    sps_ratio = rows["with"]["steps_per_s"] / rows["without"]["steps_per_s"]
    targets = {
        "p99_ratio": {"value": p99_ratio, "target": f"<= {1 + TARGET:.2f}", "ok": p99_ratio <= 1 + TARGET},
        "steps_ratio": {"value": sps_ratio, "target": f">= {1 - TARGET:.2f}", "ok": sps_ratio >= 1 - TARGET},
    }
    print(
        f"\nmachine: {info['cpu']}, {info['nproc']} CPUs, load {info['loadavg_start']} -> {info['loadavg_end']}; "
        f"commit {info['git']['commit']}"
        + (f" + modified {', '.join(info['git']['modified'])}" if info["git"]["modified"] else "")
    )
    print(
        f"{args.rounds} rounds, {args.trials} trials and {args.sim_runs} x {args.steps}-step --sim runs per "
        f"condition and round; medians over the rounds; {total:.0f} s in all\n"
    )
    print("| condition            | onset p50 ms | onset p99 ms | offset p99 ms | --sim steps/s |")
    print("|----------------------|-------------:|-------------:|--------------:|--------------:|")
    for name, label in (("without", "robot alone"), ("with", "with view + client")):
        r = rows[name]
        print(
            f"| {label:20s} | {rt.fmt(r['onset_p50_ms'], '.3f'):>12s} | {rt.fmt(r['onset_p99_ms'], '.3f'):>12s} | "
            f"{rt.fmt(r['offset_p99_ms'], '.3f'):>13s} | {rt.fmt(r['steps_per_s'], '.1f'):>13s} |"
        )
    got = [r.get("view_messages_received", 0) for r in results["with"]]
    print(f"\nview's client received {', '.join(map(str, got))} messages (per round)")
    for name, t in targets.items():
        print(f"{name}: {t['value']:.3f} (target {t['target']}): {'met' if t['ok'] else 'MISSED'}")
    return {"machine": info, "args": vars(args), "rows": rows, "targets": targets, "rounds": results}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=2, help="alternations of the two conditions (default 2)")
    p.add_argument("--trials", type=int, default=300, help="measured onset trials per condition and round")
    p.add_argument("--warmup", type=int, default=20)
    p.add_argument("--trial-timeout", type=float, default=1.0)
    p.add_argument("--gap", type=float, default=0.005)
    p.add_argument("--budget", type=float, default=60.0, help="s at most for one set of trials")
    p.add_argument("--sim-runs", type=int, default=2, help="--sim runs per condition and round (default 2)")
    p.add_argument("--steps", type=int, default=300, help="steps of each --sim run (default 300)")
    p.add_argument("--json", metavar="PATH", default=None)
    p.add_argument("--keep", action="store_true", help="keep the temporary directory (configs, logs)")
    args = p.parse_args(argv)
    if min(args.rounds, args.trials, args.sim_runs, args.steps) < 1 or args.warmup < 0:
        p.error("--rounds, --trials, --sim-runs and --steps must be positive")
    configure("error")
    started = time.monotonic()
    info = rt.machine_info()
    try:
        with rt.workspace("minibus-viewbench-", args.keep) as (tmp, procs, model, _):
            results = measure(procs, tmp, model, args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    info["loadavg_end"] = " ".join(f"{x:.1f}" for x in os.getloadavg())
    out = report(info, args, results, time.monotonic() - started)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2))
    return 0 if all(t["ok"] for t in out["targets"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())
