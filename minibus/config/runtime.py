"""The runtime part of a robot config: robot id, bus, supervisor policy, clock, services.

``config/robot.yaml`` holds the whole robot, validated as one by :mod:`minibus.config.spec`
(every cross-reference included). This module models the sections the runtime owns
(``robot_id``, ``bus``, ``supervisor``, ``clock``, ``services``, ``trust``, ``metrics``);
the model sections (processes, dopamine, arbiter, ...) are :mod:`minibus.model`'s.
Every service entry names an importable class and its ``params``; swapping a mock adapter
for a real one is an edit of that entry.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, field_validator

from minibus.bus import BusSettings
from minibus.bus.keys import check_segment
from minibus.bus.trust import TrustSettings
from minibus.config.paths import REPO_ROOT, config_file, resolve  # noqa: F401 - re-exported
from minibus.model.config import load_yaml

RUNTIME_SECTIONS = ("robot_id", "bus", "supervisor", "clock", "services", "trust", "metrics")


def default_config_path(name: str = "robot.yaml") -> Path:
    """``config/<name>`` of the working directory if present, else of the source tree."""
    return config_file(name)


class ServiceSpec(BaseModel):
    """One service the supervisor runs: ``class`` is ``package.module:ClassName``."""

    model_config = ConfigDict(extra="forbid", populate_by_name=True)

    name: str
    cls: str = Field(alias="class")
    params: dict[str, Any] = Field(default_factory=dict)
    stepped: bool | None = Field(None, description="acknowledges clock ticks (default: the class's)")
    phase: int | None = Field(None, ge=0, le=99, description="phase of each step (default: the class's)")
    group: str | None = Field(None, description="services of one group share one child process")
    enabled: bool = True

    @field_validator("name")
    @classmethod
    def _name(cls, v: str) -> str:
        return check_segment(v, "service name")

    @field_validator("cls")
    @classmethod
    def _cls(cls, v: str) -> str:
        if ":" not in v:
            raise ValueError(f"{v!r} is not of the form package.module:ClassName")
        return v


class SupervisorPolicy(BaseModel):
    """One-for-one restart policy with exponential back-off."""

    model_config = ConfigDict(extra="forbid")

    max_restarts: int = Field(5, ge=0, description="restarts allowed within `window` seconds")
    window: float = Field(60.0, gt=0)
    backoff_initial: float = Field(0.5, ge=0, description="seconds before the first restart")
    backoff_max: float = Field(10.0, ge=0)
    stop_grace: float = Field(5.0, gt=0, description="seconds a child has to stop before SIGKILL")
    health_period: float = Field(1.0, gt=0, description="seconds between health heartbeats")
    watchdog: float = Field(
        10.0,
        ge=0,
        description="seconds a running child may stay silent (no health "
        "heartbeat) before it is killed and restarted; 0: no watchdog",
    )
    isolate: list[str] = Field(
        default_factory=lambda: ["devices"],
        description="groups that, when they keep "
        "crashing, are given up alone: the robot runs on without them, degraded",
    )


DEFAULT_DT = 1.0


class ClockSettings(BaseModel):
    model_config = ConfigDict(extra="forbid")

    dt: float | None = Field(
        None,
        gt=0,
        description="seconds of robot time per step (default: the model's "
        "homeostasis.dt and dopamine.dt, which it must equal; minibus.config.spec)",
    )
    ack_timeout: float = Field(2.0, gt=0)
    startup_timeout: float = Field(30.0, gt=0)
    max_resends: int = Field(30, ge=1, description="sim: resends of one tick before the run fails")


class MetricsSettings(BaseModel):
    """The ``metrics:`` config section."""

    model_config = ConfigDict(extra="forbid")

    enabled: bool = False
    host: str = Field("127.0.0.1", description="interface to serve on (loopback unless configured)")
    port: int = Field(9464, ge=0, le=65535, description="HTTP port of /metrics (0: any free port)")


class RuntimeConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    robot_id: str = "mini"
    bus: BusSettings = Field(default_factory=BusSettings)
    supervisor: SupervisorPolicy = Field(default_factory=SupervisorPolicy)
    clock: ClockSettings = Field(default_factory=ClockSettings)
    services: list[ServiceSpec] = Field(default_factory=list)
    trust: TrustSettings = Field(default_factory=TrustSettings)
    metrics: MetricsSettings = Field(default_factory=MetricsSettings)

    @field_validator("robot_id")
    @classmethod
    def _robot(cls, v: str) -> str:
        return check_segment(v, "robot id")

    @field_validator("services")
    @classmethod
    def _unique(cls, v: list[ServiceSpec]) -> list[ServiceSpec]:
        names = [s.name for s in v]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ValueError(f"duplicate service names: {sorted(dup)}")
        return v


def read_yaml(path: str | Path) -> dict[str, Any]:
    """The robot config file as a mapping; a missing or malformed file is a ConfigError."""
    return load_yaml(path)
