"""``minibus play FILE``: republish a recording onto a bus at its own rate.

Messages go out on their recorded keys (under ``--robot ID``'s prefix when given), in
recorded order, spaced as they were received (divided by ``--rate``). The clock's ticks
and acknowledgements are left out unless ``--clock``: replayed ticks would step the
services of a robot running on that bus.
"""

from __future__ import annotations

import argparse
import sys
import time

import zenoh

from minibus.bus import open_session
from minibus.cli.common import add_connection_args, client_settings, load, non_negative
from minibus.errors import UserError
from minibus.observe.progress import Progress
from minibus.record.recording import open_recording, selector


def bound(text: str) -> tuple[str, float]:
    """argparse type of --start/--end: ``N`` (a step) or ``Ns`` (seconds into the recording)."""
    try:
        if text.endswith("s"):
            value = float(text[:-1])
            kind = "time"
        else:
            value = int(text)
            kind = "step"
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: say a step (40) or seconds into the recording (12.5s)") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= 0")
    return kind, value


def register(sub) -> None:
    p = sub.add_parser(
        "play", help="republish a recording onto a bus at its own rate", description=__doc__.splitlines()[0]
    )
    p.add_argument("file", metavar="FILE.mcap")
    p.add_argument("--rate", type=non_negative, default=1.0, help="speed factor (2: twice as fast; 0: at once)")
    p.add_argument("--loop", action="store_true", help="start again at the end (Ctrl-C stops)")
    p.add_argument(
        "--topics",
        action="append",
        default=[],
        metavar="PATTERN",
        help="only keys matching PATTERN, relative to mini/<robot>/ (repeatable)",
    )
    p.add_argument("--exclude", action="append", default=[], metavar="PATTERN", help="leave out these keys")
    p.add_argument("--clock", action="store_true", help="republish clock ticks and acknowledgements too")
    p.add_argument("--start", type=bound, default=None, metavar="STEP|Ss", help="first step (or time) to play")
    p.add_argument("--end", type=bound, default=None, metavar="STEP|Ss", help="last step (or time) to play")
    p.add_argument("--recover", action="store_true", help="play the complete chunks of an unclosed file")
    add_connection_args(p)
    p.set_defaults(func=run)


def _window(args, first_ns: int):
    def inside(m) -> bool:
        for b, after in ((args.start, True), (args.end, False)):
            if b is None:
                continue
            kind, value = b
            x = m.step if kind == "step" else (m.log_ns - first_ns) / 1e9
            if (after and x < value) or (not after and x > value):
                return False
        return True

    return inside


def run(args) -> int:
    rec = open_recording(args.file, recover=args.recover)
    config, _raw, _vocab = load(args)
    settings, robot = client_settings(args, config)
    if args.robot is None:
        robot = rec.info.robot_id
    src = f"mini/{rec.info.robot_id}/"
    dst = f"mini/{robot}/"
    exclude = list(args.exclude) + ([] if args.clock else ["clock/*"])
    keep = selector(rec.info.robot_id, args.topics, exclude, health=True)
    first = next(iter(rec.messages()), None)
    if first is None:
        raise UserError(f"{args.file}: no messages to play")
    inside = _window(args, first.log_ns)
    total = sum(1 for m in rec.messages(keep) if inside(m))
    if total == 0:
        raise UserError(f"{args.file}: no message matches --topics/--start/--end")
    session = open_session(settings)
    publishers: dict[str, zenoh.Publisher] = {}
    sent = 0
    try:
        while True:
            with Progress(total, label="play") as bar:
                t0 = None
                start = time.monotonic()
                for i, m in enumerate(m for m in rec.messages(keep) if inside(m)):
                    if t0 is None:
                        t0 = m.log_ns
                    if args.rate > 0:
                        delay = start + (m.log_ns - t0) / 1e9 / args.rate - time.monotonic()
                        if delay > 0:
                            time.sleep(delay)
                    key = dst + m.key[len(src) :]
                    pub = publishers.get(key)
                    if pub is None:
                        pub = publishers[key] = session.declare_publisher(
                            key, congestion_control=zenoh.CongestionControl.BLOCK
                        )
                    pub.put(m.data)
                    sent += 1
                    bar.update(i + 1)
            if not args.loop:
                break
    except KeyboardInterrupt:
        pass
    finally:
        time.sleep(0.1)  # let the session flush
        for pub in publishers.values():
            pub.undeclare()
        session.close()
    print(f"minibus: played {sent} messages of {args.file} on {dst}*", file=sys.stderr)
    return 0
