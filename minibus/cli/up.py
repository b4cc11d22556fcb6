"""``minibus up``: start the services of a robot config under the supervisor."""

from __future__ import annotations

import asyncio
import sys

from minibus.cli.common import load
from minibus.errors import UserError
from minibus.log import configure
from minibus.supervisor import Supervisor


def register(sub) -> None:
    p = sub.add_parser("up", help="start the robot's services (Ctrl-C stops them all)",
                       description="Start every service of the config as a supervised child process, "
                                   "with the embedded Zenoh router and the clock in this process.")
    p.add_argument("--config", default=None, help="robot config (default: config/robot.yaml)")
    p.add_argument("--sim", action="store_true", help="lock-stepped simulation: run --steps steps as fast as possible")
    p.add_argument("--steps", type=int, default=None, help="number of steps (required with --sim)")
    p.add_argument("--tick", type=float, default=None, metavar="S",
                   help="wall seconds per tick in real time (default: the config's clock.dt)")
    p.add_argument("--endpoint", default=None, help="embedded router endpoint (default: the config's bus.endpoint)")
    p.add_argument("--log-level", default=None, help="debug, info, warning, error")
    p.set_defaults(func=run)


def run(args) -> int:
    from pathlib import Path

    args.config = Path(args.config) if args.config else None
    args.connect = args.robot = None
    config, raw, vocabulary = load(args)
    if args.sim and not args.steps:
        raise UserError("--sim needs --steps N")
    if args.steps is not None and args.steps < 1:
        raise UserError("--steps must be at least 1")
    if args.tick is not None and args.tick <= 0:
        raise UserError("--tick must be positive")
    if args.endpoint:
        config.bus.endpoint = args.endpoint
    configure(args.log_level)
    if not config.services:
        raise UserError("the config lists no services")

    async def started(sup: Supervisor) -> None:
        mode = f"simulation, {args.steps} steps" if args.sim else "real time, Ctrl-C to stop"
        print(f"minibus: robot {config.robot_id!r} up with {len(sup.children)} services on "
              f"{config.bus.endpoint} ({mode})", file=sys.stderr, flush=True)

    sup = Supervisor(config, raw, vocabulary, sim=args.sim, steps=args.steps, period=args.tick,
                     log_level=args.log_level, on_started=started)
    code = asyncio.run(sup.run())
    if sup.error:
        print(f"minibus: error: {sup.error}", file=sys.stderr)
    return code
