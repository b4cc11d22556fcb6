"""LEDs through the Linux LED class: ``<root>/<name>/brightness`` (root ``/sys/class/leds``).

``leds`` maps Mini's LED names to sysfs names, e.g. ``{cheeks: "mini:red:cheeks"}``.
Commands: ``on`` (``brightness`` param, 0..1, default 1), ``off``, ``set``
(``brightness`` required); ``led`` names one LED, default all. The written value is
``round(brightness * max_brightness)``, ``max_brightness`` read from the LED's own file
(or the param). The user running Minibus needs write access (a udev rule).
"""

from __future__ import annotations

from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field

from hardware_adapters.base import ActuatorAdapter
from hardware_adapters.real._io import require
from minibus.bus.schemas import ActuatorCommand


class SysfsLedsParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    root: str = "/sys/class/leds"
    leds: dict[str, str] = Field(min_length=1, description="Mini's LED name -> sysfs LED name")
    max_brightness: int | None = Field(None, gt=0, description="default: each LED's max_brightness file")


class SysfsLeds(ActuatorAdapter):
    """Writes brightness values to sysfs LED files."""

    Params = SysfsLedsParams
    kind = "leds"

    def __init__(self, params=None, *, log=None) -> None:
        super().__init__(params, log=log)
        root = Path(self.params.root)
        self.files = {name: root / sysfs / "brightness" for name, sysfs in self.params.leds.items()}
        self.max: dict[str, int] = {}

    def open(self) -> None:
        for name, path in self.files.items():
            require(path, f"LED {name!r}")
            self.max[name] = self.params.max_brightness or _read_int(path.parent / "max_brightness") or 255

    def apply(self, command: ActuatorCommand) -> None:
        self.history.append(command)
        params = command.params
        if command.command == "off":
            brightness = 0.0
        elif command.command in ("on", "set") and (command.command == "on" or "brightness" in params):
            brightness = params.get("brightness", 1.0)
        else:
            self.log.warning(
                "actuator_command_unsupported",
                command=command.command,
                params=dict(params),
                supported=["on", "off", "set(brightness)"],
            )
            return
        if isinstance(brightness, bool) or not isinstance(brightness, (int, float)) or not 0 <= brightness <= 1:
            self.log.warning(
                "actuator_command_unsupported",
                command=command.command,
                reason=f"brightness must be 0..1, got {brightness!r}",
            )
            return
        led = params.get("led")
        if led is not None and led not in self.files:
            self.log.warning(
                "actuator_command_unsupported",
                command=command.command,
                reason=f"unknown led {led!r}",
                known=sorted(self.files),
            )
            return
        for name in [led] if led is not None else self.files:
            path = self.files[name]
            try:
                path.write_text(f"{round(brightness * self.max[name])}\n")
            except OSError as exc:
                self.failed("actuator_write_failed", path=str(path), reason=exc.strerror or str(exc))
                return
        self.ok()


def _read_int(path: Path) -> int | None:
    try:
        return int(path.read_text().strip())
    except (OSError, ValueError):
        return None
