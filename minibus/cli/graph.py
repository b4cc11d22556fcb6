"""``minibus graph``: who publishes and subscribes what, from liveliness tokens and each
service's ``topics/<service>`` answer (see minibus.observe.graph)."""

from __future__ import annotations

import json

from minibus.bus import Bus, open_session
from minibus.bus.schemas import ServiceTopics
from minibus.cli.common import add_connection_args, client_settings, load, positive
from minibus.observe.graph import build
from minibus.run import loop as event_loop


def register(sub) -> None:
    p = sub.add_parser("graph", help="who publishes and subscribes what (services and topics)")
    p.add_argument("--json", action="store_true", help="one JSON object: services and topics")
    p.add_argument(
        "--all",
        action="store_true",
        help="also show the heartbeats (health/*) and the clock's acknowledgements (clock/ack/*)",
    )
    p.add_argument("--timeout", type=positive, default=1.0, help="seconds to wait for answers")
    add_connection_args(p)
    p.set_defaults(func=run)


async def survey(bus: Bus, timeout: float, show_all: bool = False) -> dict:
    alive = [bus.keys.service_of(k, "alive") for k in await bus.alive(bus.keys.alive("*"), timeout)]
    topics = [t for _k, t in await bus.query(bus.keys.topics("*"), ServiceTopics, timeout)]
    return build(alive, topics, show_all)


async def _graph(args, settings, robot) -> dict:
    bus = Bus(open_session(settings), robot, owns_session=True)
    await bus.start()
    try:
        return await survey(bus, args.timeout, args.all)
    finally:
        await bus.close()


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(header)]
    return ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in [header, *rows]]


def run(args) -> int:
    config, _raw, _vocab = load(args)
    settings, robot = client_settings(args, config)
    graph = event_loop.run(_graph(args, settings, robot))
    if args.json:
        print(json.dumps({"robot": robot, **graph}))
        return 0
    if not graph["services"]:
        print(f"no services alive for robot {robot!r} at {', '.join(settings.connect)}")
        return 0
    join = lambda xs: "-" if xs is None else ", ".join(xs) or "-"  # noqa: E731
    lines = _table(
        ["service", "alive", "publishes", "subscribes"],
        [
            [s["service"], "yes" if s["alive"] else "no", join(s["publishes"]), join(s["subscribes"])]
            for s in graph["services"]
        ],
    )
    lines += [""] + _table(
        ["topic", "publishers", "subscribers"],
        [[t["key"], join(t["publishers"]), join(t["subscribers"])] for t in graph["topics"]],
    )
    print("\n".join(lines))
    return 0
