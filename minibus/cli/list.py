"""``minibus list``: the services alive now, from their liveliness tokens and health.

Each row has the service's ``state`` as its supervisor sees it (``running``,
``starting``, ``restarting``, ``failed``); services of a group that is restarting or was
given up are listed too, without a pid. A first line says each supervisor's state
(``running``, or ``degraded`` when a group was given up) in the table view; with
``--json`` it is the ``robot_state`` of every row.
"""

from __future__ import annotations

import json

from minibus.bus import Bus, open_session
from minibus.bus.schemas import Health, SupervisorStatus
from minibus.bus.secdir import OPERATOR
from minibus.cli.common import add_connection_args, client_settings, load, positive, printable
from minibus.run import loop as event_loop


def register(sub) -> None:
    p = sub.add_parser("list", help="list the services alive, with pid, host, uptime and counters")
    p.add_argument("--json", action="store_true", help="one JSON object per line")
    p.add_argument("--timeout", type=positive, default=1.0, help="seconds to wait for answers")
    add_connection_args(p)
    p.set_defaults(func=run)


async def survey(bus: Bus, timeout: float) -> list[dict]:
    """Every live service with its latest health (fields None when it did not answer)."""
    rows, _sups = await survey_all(bus, timeout)
    return rows


async def survey_all(bus: Bus, timeout: float) -> tuple[list[dict], list[SupervisorStatus]]:
    """The rows of :func:`survey` and the supervisors' statuses."""
    names = {bus.keys.service_of(k, "alive") for k in await bus.alive(bus.keys.alive("*"), timeout)}
    health = {h.service: h for _k, h in await bus.query(bus.keys.health("*"), Health, timeout)}
    sups = [s for _k, s in await bus.query(bus.keys.supervisor("*"), SupervisorStatus, timeout)]
    group_of = {}
    for sup in sups:
        for group in sup.groups.values():
            for name in group.services:
                group_of[name] = (sup, group)
                if group.state in ("restarting", "failed"):
                    names.add(name)  # not alive now, and the user must see why
    rows = []
    for name in sorted(names):
        h = health.get(name)
        row = {"service": name, **(h.model_dump(exclude={"v", "service"}) if h else {})}
        if name in group_of:
            sup, group = group_of[name]
            # a service running without its device (up --degraded) says so itself
            row["state"] = "degraded" if group.state == "running" and h and h.state == "degraded" else group.state
            row["robot_state"] = sup.state
            if group.state in ("restarting", "failed"):
                row["pid"] = None if group.state == "failed" or name not in health else row.get("pid")
                row["restarts"] = group.restarts
                if group.reason:
                    row["reason"] = group.reason
        rows.append(row)
    return rows, sups


async def _list(args, settings, robot) -> list[dict]:
    bus = Bus(open_session(settings, identity=OPERATOR), robot, owns_session=True)
    await bus.start()
    try:
        return await survey_all(bus, args.timeout)
    finally:
        await bus.close()


COLUMNS = (
    "service",
    "state",
    "pid",
    "host",
    "uptime",
    "msgs_in",
    "msgs_out",
    "rejected",
    "dropped",
    "errors",
    "restarts",
)


def run(args) -> int:
    config, _raw, _vocab = load(args)
    settings, robot = client_settings(args, config)
    rows, sups = event_loop.run(_list(args, settings, robot))
    if args.json:
        for row in rows:
            print(json.dumps(row))
        return 0
    if not rows:
        print(f"no services alive for robot {robot!r} at {', '.join(settings.connect)}")
        return 0
    for sup in sups:
        failed = [
            printable(f"{g} ({st.reason})" if st.reason else g) for g, st in sup.groups.items() if st.state == "failed"
        ]
        print(
            f"robot {robot!r}, {printable(sup.supervisor)} on {printable(sup.host)}: {printable(sup.state)}"
            + (f"; given up: {', '.join(failed)}" if failed else "")
        )
    print(render(rows), end="", flush=True)
    return 0


NUMERIC = {"pid", "uptime", "msgs_in", "msgs_out", "rejected", "dropped", "errors", "restarts"}


def render(rows: list[dict], width: int | None = None) -> str:
    """The services as a table (rich): a header, one row each, numbers right-aligned,
    ``-`` where a service did not answer. ``width``: the terminal's (default: stdout's
    when it is one; unbounded in a pipe, so rows are never folded for ``grep``)."""
    import io
    import sys

    from rich import box
    from rich.console import Console
    from rich.table import Table
    from rich.text import Text

    tty = sys.stdout.isatty()
    utf8 = (getattr(sys.stdout, "encoding", None) or "").lower().replace("-", "") == "utf8"
    table = Table(
        box=box.SIMPLE_HEAD if utf8 else box.ASCII2,
        pad_edge=False,
        show_edge=False,
        collapse_padding=True,
        header_style="bold" if tty else "",
    )
    for c in COLUMNS:
        table.add_column(c, justify="right" if c in NUMERIC else "left", no_wrap=True)
    for r in rows:
        table.add_row(
            *(Text("-" if r.get(c) is None else f"{r[c]:.1f}" if c == "uptime" else printable(r[c])) for c in COLUMNS)
        )  # Text: a forged name is shown, never read as rich markup
    out = io.StringIO()
    Console(
        file=out,
        width=width or (None if tty else 10_000),
        force_terminal=tty,
        highlight=False,
        color_system="auto" if tty else None,
    ).print(table)
    return "\n".join(line.rstrip() for line in out.getvalue().rstrip().splitlines()) + "\n"
