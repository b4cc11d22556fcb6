"""``minibus doctor [--config FILE]``: opens every real device the config names, one line each.

Each enabled service with an ``adapter`` param (the sensor and actuator services) has its
adapter built and opened, then closed at once, as the service would at start: a serial
port, an input device, the camera, an IIO path, the speaker's program. A line says
``ok``, ``missing`` (the adapter's ConfigError: no such path, program or camera),
``permission denied`` or ``failed``, then the adapter and what went wrong; mock adapters
are ``mock`` (nothing to open). Exit status 1 when one device failed, else 0.
``minibus up`` runs the same checks first (:func:`failing`) and refuses to start with a
failed device unless ``--degraded``.
"""

from __future__ import annotations

import asyncio
import inspect
from dataclasses import dataclass
from typing import Any

from minibus.cli.common import load
from minibus.errors import ConfigError


@dataclass
class DeviceCheck:
    service: str
    adapter: str
    status: str  #: ok, mock, missing, permission denied, failed
    detail: str = ""

    @property
    def failed(self) -> bool:
        return self.status not in ("ok", "mock")

    def line(self, width: int = 12) -> str:
        return f"{self.service:<{width}} {self.status:<17} {self.adapter}" + (f": {self.detail}" if self.detail else "")


def _open_close(adapter: Any) -> None:
    for method in (adapter.open, adapter.close):
        result = method()
        if inspect.isawaitable(result):
            asyncio.run(_wait(result))


async def _wait(result: Any) -> None:
    await result


def check(name: str, params: dict[str, Any]) -> DeviceCheck:
    """Build and open the adapter of the service ``name`` (its ``params``); close it again."""
    from hardware_adapters.base import Adapter
    from minibus.config.imports import load_class

    path = str(params["adapter"])
    try:
        cls = load_class(path, Adapter, "adapter")
        if path.startswith("hardware_adapters.mock.") or callable(getattr(cls, "inject", None)):
            return DeviceCheck(name, path, "mock")
        adapter = cls(params.get("adapter_params") or {})
    except ConfigError as exc:
        return DeviceCheck(name, path, "failed", str(exc))
    try:
        _open_close(adapter)
    except ConfigError as exc:
        return DeviceCheck(name, path, "missing", str(exc))
    except PermissionError as exc:
        return DeviceCheck(name, path, "permission denied", f"{exc.filename or ''} {exc.strerror or ''}".strip())
    except Exception as exc:  # noqa: BLE001 - any device error is this device's line
        try:
            adapter.close()
        except Exception:  # noqa: BLE001
            pass
        return DeviceCheck(name, path, "failed", f"{type(exc).__name__}: {exc}"[:300])
    return DeviceCheck(name, path, "ok")


def checks(config, groups: set[str] | None = None) -> list[DeviceCheck]:
    """The checks of every enabled service with an adapter (of ``groups`` only, if given)."""
    out = []
    for s in config.services:
        if not s.enabled or "adapter" not in s.params:
            continue
        if groups is not None and (s.group or s.name) not in groups:
            continue
        out.append(check(s.name, s.params))
    return out


def failing(config, groups: set[str] | None = None) -> list[DeviceCheck]:
    return [c for c in checks(config, groups) if c.failed]


def register(sub) -> None:
    p = sub.add_parser(
        "doctor",
        help="open every device the config names and say, one line each, if it works",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("--config", default=None, help="robot config (default: config/robot.yaml)")
    p.set_defaults(func=run)


def run(args) -> int:
    from pathlib import Path

    args.config = Path(args.config) if args.config else None
    config, _, _ = load(args)
    results = checks(config)
    width = max([12] + [len(c.service) for c in results])
    for c in results:
        print(c.line(width))
    bad = [c.service for c in results if c.failed]
    if bad:
        print(f"minibus doctor: {len(bad)} of {len(results)} devices failed: {', '.join(bad)}")
        return 1
    print(f"minibus doctor: {len(results)} devices, none failed")
    return 0
