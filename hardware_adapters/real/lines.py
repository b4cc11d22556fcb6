"""Eyes and motors as line-oriented sinks: a serial tty to a microcontroller (opened by
pyserial at ``baudrate``), a FIFO, a file.

Each command becomes one line: ``format: json`` (default) writes
``{"command": ..., "params": {...}, "expression": ..., "t": ...}``; ``format: text``
writes ``template`` formatted with ``{command}`` and the params (e.g.
``"EYES {command} {color}"``). Writes never block: a full FIFO or busy tty drops the
line with an ``actuator_write_failed`` warning.
"""

from __future__ import annotations

import json
import os
import stat
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from hardware_adapters.base import ActuatorAdapter
from hardware_adapters.real._io import open_fd, require
from minibus.bus.schemas import ActuatorCommand


class LineSinkParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    path: str = Field(description="tty, FIFO or file to write lines to (must exist)")
    baudrate: int = Field(9600, gt=0, description="speed of a serial tty (8N1)")
    format: Literal["json", "text"] = "json"
    template: str = Field("{command}", description="format: text; fields: command and the params")


class LineSink(ActuatorAdapter):
    """Writes each command as one line to a character device or file, without blocking."""

    Params = LineSinkParams

    def __init__(self, params=None, *, log=None) -> None:
        super().__init__(params, log=log)
        self.fd: int | None = None
        self.port: Any = None  # the pyserial port of a tty

    def open(self) -> None:
        what = f"{self.kind or 'line'} sink"
        path = require(self.params.path, what)
        fifo = stat.S_ISFIFO(path.stat().st_mode)
        # a FIFO opened read-write never fails for want of a reader (Linux)
        self.fd, self.port = open_fd(path, os.O_RDWR if fifo else os.O_WRONLY | os.O_APPEND, self.params.baudrate, what)

    def close(self) -> None:
        if self.port is not None:
            self.port.close()  # closes its descriptor too
        elif self.fd is not None:
            os.close(self.fd)
        self.port, self.fd = None, None

    def line(self, command: ActuatorCommand) -> str:
        if self.params.format == "json":
            return json.dumps(
                {
                    "command": command.command,
                    "params": dict(command.params),
                    "expression": command.expression,
                    "t": command.t,
                }
            )
        return self.params.template.format(command=command.command, **command.params)

    def apply(self, command: ActuatorCommand) -> None:
        self.history.append(command)
        try:
            data = (self.line(command) + "\n").encode()
        except (KeyError, IndexError, ValueError) as exc:
            self.log.warning(
                "actuator_command_unsupported",
                command=command.command,
                reason=f"template needs {exc}",
                template=self.params.template,
            )
            return
        try:
            if self.fd is None:
                raise OSError("not open")
            while data:
                data = data[os.write(self.fd, data) :]
        except BlockingIOError:
            self.failed("actuator_write_failed", path=self.params.path, reason="device busy, line dropped")
            return
        except OSError as exc:
            self.failed("actuator_write_failed", path=self.params.path, reason=exc.strerror or str(exc))
            return
        self.ok()


class SerialEyes(LineSink):
    """Mini's eye screens driven by a controller on a serial line."""

    kind = "eyes"


class SerialMotors(LineSink):
    """Mini's motors driven by a controller on a serial line."""

    kind = "motors"
