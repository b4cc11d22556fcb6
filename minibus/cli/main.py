"""The ``minibus`` command: parses arguments and delegates to one module per subcommand.

Each subcommand module exposes ``register(subparsers)``, which adds its parser and sets
``func`` (``args -> int`` exit status) as a default. A :class:`minibus.errors.UserError`
raised anywhere below becomes one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from minibus.errors import UserError
from minibus.run import loop as event_loop

SUBCOMMANDS = (
    "up",
    "pub",
    "echo",
    "list",
    "experiment",
    "train",
    "sweep",
    "security",
    "record",
    "info",
    "play",
    "replay",
    "view",
    "hz",
    "graph",
    "doctor",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="minibus", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in SUBCOMMANDS:
        try:
            module = importlib.import_module(f"minibus.cli.{name}")
        except ModuleNotFoundError as exc:  # a subcommand not built yet
            if exc.name != f"minibus.cli.{name}":
                raise
            continue
        module.register(sub)
    return parser


SELF_LOGGING = ("up", "replay")  #: verbs that configure their own logging (level flags)


def main(argv: list[str] | None = None) -> int:
    # a config's classes are found in the working directory too, as with `python -m`
    # (appended: an installed package is never shadowed); children inherit the path
    if os.getcwd() not in sys.path:
        sys.path.append(os.getcwd())
    try:  # Ctrl-C while the subcommands are still imported: exit 130, no traceback
        parser = build_parser()
    except KeyboardInterrupt:
        return 130
    args = parser.parse_args(argv)
    if args.command not in SELF_LOGGING:
        # a tool's own log lines (a refused payload, a stalled publisher) go to stderr,
        # never into its output (`minibus echo --json | jq`); MINIBUS_LOG_LEVEL sets the level
        from minibus.log import configure

        configure()
    try:
        event_loop.kind()  # a bad MINIBUS_LOOP fails every verb alike, loop or not
        return int(args.func(args) or 0)
    except UserError as exc:
        print(f"minibus: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # `minibus echo ... | head`: the reader left; not an error of ours
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
