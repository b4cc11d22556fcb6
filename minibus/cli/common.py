"""Options shared by the CLI tools: config, robot id and where to connect."""

from __future__ import annotations

import argparse
from pathlib import Path

from minibus.bus import BusSettings
from minibus.config import RuntimeConfig, default_config_path, parse_runtime, read_yaml, vocabulary_of
from minibus.schemas import Vocabulary


def add_connection_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", type=Path, default=None, help="robot config (default: config/robot.yaml)")
    p.add_argument("--connect", metavar="ENDPOINT", default=None,
                   help="Zenoh router to connect to (default: the config's embedded router endpoint)")
    p.add_argument("--robot", metavar="ID", default=None, help="robot id (default: the config's)")


def load(args) -> tuple[RuntimeConfig, dict, Vocabulary]:
    """The runtime config, raw config and vocabulary named by ``--config``."""
    path = args.config or default_config_path()
    raw = read_yaml(path) if (args.config is not None or path.exists()) else {}
    return parse_runtime(raw, str(path)), raw, vocabulary_of(raw)


def client_settings(args, config: RuntimeConfig) -> tuple[BusSettings, str]:
    """Bus settings of a CLI tool (always a client) and the robot id to use."""
    bus = config.bus
    connect = [args.connect] if args.connect else bus.connect_endpoints()
    settings = BusSettings(mode="client", endpoint=bus.endpoint, connect=connect,
                           multicast_scouting=bus.multicast_scouting, zenoh=bus.zenoh)
    return settings, args.robot or config.robot_id
