"""``minibus list``: the services alive now, from their liveliness tokens and health."""

from __future__ import annotations

import asyncio
import json

from minibus.bus import Bus, open_session
from minibus.cli.common import add_connection_args, client_settings, load, positive
from minibus.schemas import Health
from minibus.security import OPERATOR


def register(sub) -> None:
    p = sub.add_parser("list", help="list the services alive, with pid, host, uptime and counters")
    p.add_argument("--json", action="store_true", help="one JSON object per line")
    p.add_argument("--timeout", type=positive, default=1.0, help="seconds to wait for answers")
    add_connection_args(p)
    p.set_defaults(func=run)


async def survey(bus: Bus, timeout: float) -> list[dict]:
    """Every live service with its latest health (fields None when it did not answer)."""
    names = sorted(bus.keys.service_of(k, "alive") for k in await bus.alive(bus.keys.alive("*"), timeout))
    health = {h.service: h for _k, h in await bus.query(bus.keys.health("*"), Health, timeout)}
    rows = []
    for name in names:
        h = health.get(name)
        rows.append({"service": name, **(h.model_dump(exclude={"v", "service"}) if h else {})})
    return rows


async def _list(args, settings, robot) -> list[dict]:
    bus = Bus(open_session(settings, identity=OPERATOR), robot, owns_session=True)
    await bus.start()
    try:
        return await survey(bus, args.timeout)
    finally:
        await bus.close()


COLUMNS = ("service", "pid", "host", "uptime", "msgs_in", "msgs_out", "rejected", "dropped", "errors", "restarts")


def run(args) -> int:
    config, _raw, _vocab = load(args)
    settings, robot = client_settings(args, config)
    rows = asyncio.run(_list(args, settings, robot))
    if args.json:
        for row in rows:
            print(json.dumps(row))
        return 0
    if not rows:
        print(f"no services alive for robot {robot!r} at {', '.join(settings.connect)}")
        return 0
    table = [[("-" if r.get(c) is None else f"{r[c]:.1f}" if c == "uptime" else str(r[c])) for c in COLUMNS]
             for r in rows]
    widths = [max(len(c), *(len(t[i]) for t in table)) for i, c in enumerate(COLUMNS)]
    print("  ".join(c.ljust(w) for c, w in zip(COLUMNS, widths)))
    for t in table:
        print("  ".join(v.ljust(w) for v, w in zip(t, widths)))
    return 0
