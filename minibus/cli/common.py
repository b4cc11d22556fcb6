"""Options shared by the CLI tools: config, robot id and where to connect."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from pydantic import ValidationError

from minibus.bus import BusSettings
from minibus.bus.keys import check_segment
from minibus.bus.schemas import Vocabulary
from minibus.config.runtime import RuntimeConfig, default_config_path, read_yaml
from minibus.config.spec import parse_runtime, vocabulary_of
from minibus.errors import UserError, format_validation_error


def seed_arg(text: str) -> int:
    """argparse type of ``--seed``: a whole number >= 0."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 0:
        raise argparse.ArgumentTypeError("a seed is a whole number >= 0")
    return value


def _seconds(text: str, allow_zero: bool) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        raise argparse.ArgumentTypeError("must be >= 0" if allow_zero else "must be > 0")
    return value


def positive(text: str) -> float:
    """argparse type of a duration that must be > 0 (seconds)."""
    return _seconds(text, allow_zero=False)


def non_negative(text: str) -> float:
    """argparse type of a duration that must be >= 0 (seconds)."""
    return _seconds(text, allow_zero=True)


def port_arg(text: str) -> int:
    """argparse type of a TCP port: 0 (any free port) .. 65535."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number") from None
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError("a port is 0..65535 (0: any free port)")
    return value


def add_connection_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", type=Path, default=None, help="robot config (default: config/robot.yaml)")
    p.add_argument(
        "--connect",
        metavar="ENDPOINT",
        default=None,
        help="Zenoh router to connect to (default: the config's embedded router endpoint)",
    )
    p.add_argument("--robot", metavar="ID", default=None, help="robot id (default: the config's)")
    p.add_argument(
        "--security",
        metavar="DIR",
        default=None,
        help="connect as the operator of this security directory (`minibus security init`; "
        "default: the config's bus.security)",
    )


def load(args) -> tuple[RuntimeConfig, dict, Vocabulary]:
    """The runtime config, raw config and vocabulary named by ``--config``."""
    path = args.config or default_config_path()
    raw = read_yaml(path) if (args.config is not None or path.exists()) else {}
    return parse_runtime(raw, str(path)), raw, vocabulary_of(raw)


def client_settings(args, config: RuntimeConfig) -> tuple[BusSettings, str]:
    """Bus settings of a CLI tool (always a client) and the robot id to use."""
    bus = config.bus
    connect = [args.connect] if args.connect else bus.connect_endpoints()
    if not args.connect and bus.mode == "embedded" and not bus.connect:
        from minibus.run.endpoints import running_endpoint

        # a `minibus up` of this config runs: where it listens (a --sim robot's port is free)
        running = running_endpoint(getattr(args, "config", None) or default_config_path())
        connect = [running] if running else connect
    else:
        running = None
    try:
        settings = BusSettings(
            mode="client",
            endpoint=bus.endpoint,
            connect=connect,
            multicast_scouting=bus.multicast_scouting,
            zenoh=bus.zenoh,
            security=getattr(args, "security", None) or bus.security,
        )
    except (ValidationError, ValueError) as exc:
        msg = format_validation_error(exc, first=True) if isinstance(exc, ValidationError) else str(exc)
        if running:
            from minibus.run.endpoints import run_file_of

            where = run_file_of(getattr(args, "config", None) or default_config_path())
            raise UserError(
                f"the run file {where} of a running `minibus up` names a bad endpoint: {msg} "
                "(remove it, or give --connect)"
            ) from None
        raise UserError(f"--connect: {msg}") from None
    try:
        robot = check_segment(args.robot, "robot id") if args.robot else config.robot_id
    except ValueError as exc:
        raise UserError(f"--robot: {exc}") from None
    return settings, robot


def printable(text: object) -> str:
    """``text`` safe to print on a terminal: control and format characters (escape
    sequences, carriage returns, newlines, bidi overrides) shown as ``\\x1b``-style escapes,
    so a message from the bus cannot clear the screen, retitle the terminal or forge a row."""
    s = str(text)
    if s.isprintable():
        return s
    return "".join(ch if ch.isprintable() else ch.encode("unicode_escape").decode("ascii") for ch in s)
