"""``minibus view``: serve the robot's bus on a Foxglove WebSocket until Ctrl-C."""

from __future__ import annotations

import asyncio
import signal
import sys

from pydantic import ValidationError

from minibus.bus import Bus, open_session
from minibus.bus.keys import check_segment
from minibus.cli.common import add_connection_args, client_settings, load, port_arg, positive
from minibus.config.spec import spec_of
from minibus.errors import UserError
from minibus.observe.catalog import catalog_of
from minibus.observe.topics import TOPICS
from minibus.observe.view import DEFAULT_PORT, DEFAULT_TOPICS, FoxgloveView
from minibus.run import loop as event_loop
from minibus.service import ServiceContext, _first_error

LAYOUT = "config/foxglove/minibus-layout.json"


def register(sub) -> None:
    p = sub.add_parser(
        "view",
        help="serve the bus on a Foxglove WebSocket (live view in Foxglove)",
        description="Serve the robot's telemetry on a Foxglove WebSocket "
        f"(open ws://HOST:PORT in Foxglove; ready layout: {LAYOUT}). "
        "Topics: " + ", ".join(TOPICS) + ", or a key a service of the config "
        "declares (e.g. mood)",
    )
    p.add_argument("--host", default="127.0.0.1", help="interface to serve on (default 127.0.0.1)")
    p.add_argument(
        "--port", type=port_arg, default=DEFAULT_PORT, help=f"WebSocket port (default {DEFAULT_PORT}; 0: any)"
    )
    p.add_argument(
        "--topic",
        action="append",
        default=None,
        metavar="NAME",
        help=f"serve this topic (repeatable; default: {', '.join(DEFAULT_TOPICS)})",
    )
    p.add_argument("--duration", type=positive, default=None, metavar="S", help="stop after S seconds")
    p.add_argument("--name", default="view", help="service name on the bus (default: view)")
    add_connection_args(p)
    p.set_defaults(func=run)


async def _serve(view: FoxgloveView, settings, duration: float | None) -> None:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    bus = Bus(open_session(settings), view.ctx.robot_id, view.ctx.vocabulary, log=view.log, owns_session=True)
    try:
        await view.start(bus)
    except BaseException:
        await bus.close()
        raise
    try:
        print(
            f"minibus: Foxglove WebSocket on {view.url} for robot {view.ctx.robot_id!r} "
            f"({len(view.config.topics) + len(view.config.keys)} topics); in Foxglove: Open connection → Foxglove WebSocket, "
            f"layout {LAYOUT}; Ctrl-C stops",
            file=sys.stderr,
            flush=True,
        )
        try:
            await asyncio.wait_for(stop.wait(), duration)
        except TimeoutError:
            pass
    finally:
        await view.stop()


def run(args) -> int:
    config, raw, vocab = load(args)
    settings, robot = client_settings(args, config)
    topics = args.topic or list(DEFAULT_TOPICS)
    own = [t for t in topics if t not in TOPICS]  # keys services declare (the catalog says their models)
    if own:
        catalog = catalog_of(raw)
        if unknown := [t for t in own if catalog.named(t) is None]:
            topics = unknown  # refused by the params, as a name of no key is
        else:
            topics = [t for t in topics if t in TOPICS]
    params = {"host": args.host, "port": args.port, "topics": topics, "keys": own}
    try:
        view_config = FoxgloveView.Config.from_spec(spec_of(raw), params)
    except ValidationError as exc:
        raise UserError(f"--topic: {_first_error(exc).split(': ', 1)[-1]}") from None
    ctx = ServiceContext(
        name=args.name,
        robot_id=robot,
        settings=view_config,
        bus=settings,
        vocabulary=vocab,
        health_period=config.supervisor.health_period,
    )
    try:
        check_segment(args.name, "--name")
    except ValueError as exc:
        raise UserError(str(exc)) from None
    view = FoxgloveView(ctx)
    try:
        event_loop.run(_serve(view, settings, args.duration))
    except KeyboardInterrupt:
        pass
    return 0
