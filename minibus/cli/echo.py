"""``minibus echo TOPIC``: print the messages of a topic as a live table or JSON lines."""

from __future__ import annotations

import asyncio
import json
import math
import os
import sys
import types
import typing

from minibus.bus import Bus, open_session
from minibus.bus.keys import Keys
from minibus.bus.secdir import OPERATOR
from minibus.cli.common import add_connection_args, client_settings, load, positive, printable
from minibus.errors import UserError
from minibus.observe.catalog import catalog_of
from minibus.observe.topics import TOPICS, resolve, sensor_models
from minibus.run import loop as event_loop


def register(sub) -> None:
    p = sub.add_parser(
        "echo",
        help="print the messages of a topic",
        description="Topics: "
        + ", ".join([*TOPICS, "sensor/<kind>", "actuator/<kind>"])
        + ", or a key a service of the config declares (e.g. mood)",
    )
    p.add_argument("topic")
    p.add_argument("--json", action="store_true", help="JSON lines instead of a table")
    p.add_argument("--count", type=int, default=None, help="stop after N messages")
    p.add_argument(
        "--where",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="only messages whose FIELD equals VALUE (repeatable), e.g. --where action=eat; "
        "null (or None) for no value",
    )
    p.add_argument("--timeout", type=positive, default=None, help="stop after S seconds")
    add_connection_args(p)
    p.set_defaults(func=run)


def _cell(value) -> str:
    if isinstance(value, float):
        return f"{value:.3f}"
    if isinstance(value, dict):
        return " ".join(f"{printable(k)}={_cell(v)}" for k, v in value.items()) or "-"
    if isinstance(value, list):
        return ",".join(map(printable, value)) or "-"
    return "-" if value is None else printable(value)


class Table:
    """Fixed columns from the model's fields; widths grow to fit and the header repeats."""

    def __init__(self, model, prefix: str) -> None:
        self.fields = [f for f in model.model_fields if f != "v"]
        self.prefix = prefix
        self.widths = [max(len(f), 6) for f in ["key", *self.fields]]
        self.rows = 0

    def line(self, cells: list[str]) -> str:
        return "  ".join(c.ljust(w) for c, w in zip(cells, self.widths)).rstrip()

    def row(self, key: str, msg) -> str:
        data = msg.model_dump()
        cells = [key.removeprefix(self.prefix), *(_cell(data[f]) for f in self.fields)]
        grew = False
        for i, c in enumerate(cells):
            if len(c) > self.widths[i] and len(c) <= 48:
                self.widths[i], grew = len(c), True
        out = []
        if self.rows % 40 == 0 or grew:
            out.append(self.line(["key", *self.fields]))
        self.rows += 1
        out.append(self.line(cells))
        return "\n".join(out)


def _text(value, typed: bool = True) -> str:
    """How a field compares in ``--where``: booleans and None (also spelled null, as in
    the JSON) case-insensitively."""
    if not typed:
        low = value.lower()
        return "none" if low == "null" else low if low in ("true", "false", "none") else value
    return "none" if value is None else str(value).lower() if isinstance(value, bool) else str(value)


def _matches(value, text: str) -> bool:
    """Whether a field's ``value`` is what ``--where`` says: numbers as numbers (``t=5``
    matches 5.0), everything else as text (:func:`_text`)."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        try:
            return float(text) == value
        except ValueError:
            return False
    return _text(value) == _text(text, typed=False)


def _numeric(annotation) -> bool:
    """Whether a field's type is a number (int or float, maybe constrained or optional)."""
    if annotation in (int, float):
        return True
    args = [a for a in typing.get_args(annotation) if a is not type(None)]
    origin = typing.get_origin(annotation)
    if origin is typing.Annotated:
        return _numeric(args[0])
    return origin in (typing.Union, types.UnionType) and len(args) == 1 and _numeric(args[0])


def _filters(items: list[str], model) -> list[tuple[str, str]]:
    out = []
    for item in items:
        field, sep, value = item.partition("=")
        if not sep or field not in model.model_fields:
            fields = ", ".join(f for f in model.model_fields if f != "v")
            raise UserError(f"--where {item!r}: say FIELD=VALUE with FIELD one of {fields}")
        if _numeric(model.model_fields[field].annotation) and value.lower() not in ("none", "null"):
            try:
                number = float(value)
            except ValueError:
                number = None
            if number is None or not math.isfinite(number) or "_" in value:
                raise UserError(f"--where {item!r}: {field} is a number, {value!r} is not one")
        out.append((field, value))
    return out


async def _echo(args, settings, robot, vocab) -> int:
    keys = Keys(robot)
    key, model = args.resolved
    session = open_session(settings, identity=OPERATOR)
    bus = Bus(session, robot, vocab, owns_session=True)
    bus.max_payload = args.max_payload  # what every service refuses undecoded is not copied here either
    await bus.start()
    table = Table(model, keys.prefix + "/")
    done = asyncio.Event()
    seen = 0

    where = _filters(args.where, model)

    def show(msg, k: str) -> None:
        nonlocal seen
        if done.is_set() or not all(_matches(getattr(msg, f), v) for f, v in where):
            return
        seen += 1
        try:
            if args.json:
                print(json.dumps({"key": k, **msg.model_dump(mode="json")}), flush=True)
            else:
                print(table.row(k, msg), flush=True)
        except BrokenPipeError:  # the reader (`| head`) has gone: stop, quietly
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            args.count = seen
            done.set()
            return
        if args.count is not None and seen >= args.count:
            done.set()

    # its only subscription: a stream (minibus.bus.stream), in the order of its one Zenoh subscriber
    bus.subscribe(key, model, show, with_key=True, stream=True)
    # a round trip to the router: the subscription is in place when "listening" is said
    # (what is published after that line is shown; a script may wait for it)
    await bus.alive(keys.alive("__echo_sync__"), timeout=1.0)
    print(f"minibus: echo {key}: listening", file=sys.stderr, flush=True)
    try:
        await asyncio.wait_for(done.wait(), args.timeout)
    except TimeoutError:
        pass
    finally:
        await bus.close()
    if args.count is not None and seen < args.count:
        print(f"minibus: echo {args.topic}: {seen} of {args.count} messages within {args.timeout:g} s", file=sys.stderr)
        return 1
    return 0


def run(args) -> int:
    if args.count is not None and args.count < 1:
        raise UserError("--count must be at least 1")
    config, raw, vocab = load(args)
    settings, robot = client_settings(args, config)
    args.sensor_models = sensor_models(raw)
    args.max_payload = config.trust.max_payload
    # a bad topic or filter fails before connecting; the catalog is built only for a name
    # that is no named topic (a service's own key)
    args.resolved = resolve(args.topic, Keys(robot), args.sensor_models, lambda: catalog_of(raw))
    _filters(args.where, args.resolved[1])
    try:
        code = event_loop.run(_echo(args, settings, robot, vocab))
    except KeyboardInterrupt:
        code = 0
    _exit_now(code)


def _exit_now(code: int) -> None:
    """End the process at once: the session is closed and the output flushed.

    Left to the interpreter's normal exit, Zenoh's runtimes shut down after ``atexit``
    with a timeout each, which on a loaded machine can take seconds after the session
    was closed: `echo --count N` would not end when its output does.
    """
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (BrokenPipeError, ValueError, OSError):
            pass
    os._exit(code)
