"""``minibus hz KEY``: message rate, period and size statistics of a key (like ros2 topic hz/bw)."""

from __future__ import annotations

import asyncio
import json
import sys
import time

import zenoh

from minibus.bus import open_session
from minibus.bus.keys import Keys
from minibus.bus.mailbox import _inline
from minibus.cli.common import add_connection_args, client_settings, load, positive
from minibus.errors import UserError
from minibus.observe.rates import RateStats, line
from minibus.observe.topics import TOPICS, resolve, sensor_models
from minibus.run import loop as event_loop


def register(sub) -> None:
    p = sub.add_parser(
        "hz",
        help="message rate, period and size statistics of a key",
        description="KEY is a topic name (" + ", ".join([*TOPICS, "sensor/<kind>"]) + ") or a key "
        "expression under mini/<robot>/ (e.g. 'dopamine/eat', 'action/*/status', '**', "
        "or 'mood', a key a service declares). "
        "Payloads are measured as they travel; nothing is decoded.",
    )
    p.add_argument("key")
    p.add_argument("--window", type=int, default=1000, help="messages in the sliding window (default 1000)")
    p.add_argument("--period", type=positive, default=1.0, metavar="S", help="seconds between reports (default 1)")
    p.add_argument("--count", type=int, default=None, help="stop after N messages")
    p.add_argument("--duration", type=positive, default=None, metavar="S", help="stop after S seconds")
    p.add_argument("--json", action="store_true", help="one JSON object per report")
    add_connection_args(p)
    p.set_defaults(func=run)


def key_expr(text: str, keys: Keys, sensors=None) -> tuple[str, str]:
    """``(full key expression, label)`` of a topic name or a key expression under the robot."""
    family = text.partition("/")[0]
    if text in TOPICS or family == "sensor" or (family == "actuator" and "/" in text):
        key = resolve(text, keys, sensors)[0]
    else:
        key = f"{keys.prefix}/{text.strip('/')}"
    try:
        zenoh.KeyExpr(key)
    except zenoh.ZError:
        raise UserError(f"{text!r} is not a valid key expression") from None
    return key, keys.relative(key)


async def _hz(args, settings, keys: Keys) -> int:
    key, label = key_expr(args.key, keys, getattr(args, "sensor_models", None))
    stats = RateStats(args.window)
    done = asyncio.Event()
    loop = asyncio.get_running_loop()

    def on_sample(sample) -> None:  # a Zenoh thread
        stats.add(time.monotonic(), len(sample.payload.to_bytes()), str(sample.key_expr))
        if args.count is not None and stats.count >= args.count:
            try:
                loop.call_soon_threadsafe(done.set)
            except RuntimeError:
                pass

    session = open_session(settings)
    try:
        sub = session.declare_subscriber(key, _inline(on_sample))
        end = None if args.duration is None else loop.time() + args.duration
        try:
            while not done.is_set():
                wait = args.period if end is None else min(args.period, end - loop.time())
                if wait <= 0:
                    break
                try:
                    await asyncio.wait_for(done.wait(), wait)
                except TimeoutError:
                    pass
                if not done.is_set() and (end is None or loop.time() < end):
                    _print(args, label, stats)
        finally:
            sub.undeclare()
    finally:
        session.close()
    _print(args, label, stats, final=True)
    if args.count is not None and stats.count < args.count:
        print(f"minibus: hz {args.key}: {stats.count} of {args.count} messages", file=sys.stderr)
        return 1
    return 0


def _print(args, label: str, stats: RateStats, final: bool = False) -> None:
    report = stats.report()
    if args.json:
        print(json.dumps({"key": label, "final": final, **report}), flush=True)
    else:
        print(line(label, report), flush=True)


def run(args) -> int:
    if args.window < 2:
        raise UserError("--window must be at least 2")
    if args.count is not None and args.count < 1:
        raise UserError("--count must be at least 1")
    config, raw, _vocab = load(args)
    settings, robot = client_settings(args, config)
    args.sensor_models = sensor_models(raw)
    key_expr(args.key, Keys(robot), args.sensor_models)  # a bad key fails before connecting
    try:
        return event_loop.run(_hz(args, settings, Keys(robot)))
    except KeyboardInterrupt:
        return 0
