"""Test helpers that ship with the package, for every service's tests.

- :mod:`minibus.testing.memory`: :class:`MemoryHub` / :class:`MemoryBus`, an in-memory bus
  that runs one service's handlers without a router (unit tests).
- :mod:`minibus.testing.check`: :func:`check_service`, the checks a service author runs in CI.
- :mod:`minibus.testing.build`: :func:`build_service`, a service configured from a robot spec.
- :mod:`minibus.testing.harness`: :class:`Router` and :class:`ServiceHarness`, services on
  real, in-process Zenoh sessions on loopback (functional tests).
"""

from minibus.testing.build import build_service
from minibus.testing.check import CheckReport, ServiceCheckError, check_service, check_service_async, recorded_inputs
from minibus.testing.harness import (
    TEST_ZENOH,
    Recorder,
    Router,
    ServiceHarness,
    alive_keys,
    context,
    free_port,
    merged,
    poll_until,
    routed,
    service,
    sync,
    wait_until,
)
from minibus.testing.memory import MemoryBus, MemoryHub, Published

__all__ = [
    "TEST_ZENOH",
    "CheckReport",
    "MemoryBus",
    "MemoryHub",
    "Published",
    "Recorder",
    "Router",
    "ServiceCheckError",
    "ServiceHarness",
    "alive_keys",
    "build_service",
    "check_service",
    "check_service_async",
    "context",
    "free_port",
    "merged",
    "poll_until",
    "recorded_inputs",
    "routed",
    "service",
    "sync",
    "wait_until",
]
