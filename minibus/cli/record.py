"""``minibus record OUT.mcap``: record a running robot's bus into an MCAP file."""

from __future__ import annotations

import sys
from pathlib import Path

from minibus.cli.common import add_connection_args, client_settings, load, positive
from minibus.errors import UserError
from minibus.record.recording import RunInfo, config_bytes, sha256


def register(sub) -> None:
    p = sub.add_parser(
        "record",
        help="record the robot's bus into an MCAP file (Ctrl-C stops)",
        description="Record every message under mini/<robot>/ (health excluded unless --health) "
        "into OUT, one channel per key with its JSON Schema. Ctrl-C closes the file.",
    )
    p.add_argument("out", metavar="OUT.mcap")
    p.add_argument(
        "--topics",
        action="append",
        default=[],
        metavar="PATTERN",
        help="only keys matching PATTERN, relative to mini/<robot>/ (repeatable), e.g. 'dopamine/*'",
    )
    p.add_argument("--exclude", action="append", default=[], metavar="PATTERN", help="leave out these keys")
    p.add_argument("--health", action="store_true", help="record health/* heartbeats too")
    p.add_argument("--duration", type=positive, default=None, metavar="S", help="stop after S seconds")
    p.add_argument("--progress", action="store_true", help="show progress even when stderr is not a terminal")
    p.add_argument("--seed", type=int, default=None, help="the seed the robot runs with (for replay)")
    p.add_argument("--model", default=None, help="the model file the robot started from (for replay)")
    add_connection_args(p)
    p.set_defaults(func=run)


def check_out(out: str | Path, option: str = "OUT") -> Path:
    path = Path(out)
    if path.suffix != ".mcap":
        raise UserError(f"{option} {out}: a recording's name ends in .mcap")
    if not path.resolve().parent.is_dir():
        raise UserError(f"{option} {out}: directory {path.resolve().parent} does not exist")
    return path


def run(args) -> int:
    config, raw, _vocab = load(args)
    settings, robot = client_settings(args, config)
    out = check_out(args.out)
    model = None
    if args.model is not None:
        if not Path(args.model).is_file():
            raise UserError(f"--model {args.model}: no such file")
        model = str(Path(args.model).resolve())
    info = RunInfo(
        robot_id=robot,
        seed=args.seed,
        dt=config.clock.dt,
        config_sha256=sha256(config_bytes(raw)),
        model_sha256=sha256(Path(model).read_bytes()) if model else "",
        model_path=model or "",
        topics=args.topics,
        exclude=args.exclude,
        recorder="record",
    )
    from dataclasses import asdict

    from minibus.record.recorder import record

    spec = {
        "bus": settings.model_dump(),
        "robot_id": robot,
        "out": str(out),
        "info": asdict(info),
        "config": raw,
        "model": model,
        "topics": args.topics,
        "exclude": args.exclude,
        "health": args.health,
        "progress": args.progress or sys.stderr.isatty(),
        "duration": args.duration,
    }
    record(spec)
    return 0
