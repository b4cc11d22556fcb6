"""Speaker: run a command per sound, or append each command to a file.

``command`` is an argument template, each argument formatted with the command's name
(``{command}``) and params, e.g. ``["espeak", "{text}"]`` or ``["aplay", "sounds/{sound}.wav"]``;
it is started without a shell and not waited for (one that outlives ``timeout`` seconds
is killed on the next command or at close). ``file`` appends one JSON line per command
(a recorder, or a FIFO read by a sound daemon). With neither, each command is only logged
(``speaker_noop``), so the default drives nothing.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import time
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field

from hardware_adapters.base import ActuatorAdapter
from minibus.bus.schemas import ActuatorCommand
from minibus.errors import ConfigError


class CommandSpeakerParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    command: list[str] | None = Field(None, min_length=1, description="argument template, e.g. [espeak, '{text}']")
    file: str | None = Field(None, description="append each command as a JSON line")
    timeout: float = Field(30.0, gt=0, description="seconds a sound command may run")


class CommandSpeaker(ActuatorAdapter):
    """Plays sounds by running a command (or records them in a file, or just logs them)."""

    Params = CommandSpeakerParams
    kind = "speaker"

    def __init__(self, params=None, *, log=None) -> None:
        super().__init__(params, log=log)
        self.running: list[tuple[float, subprocess.Popen]] = []

    def open(self) -> None:
        p = self.params
        if p.command and shutil.which(p.command[0]) is None:
            raise ConfigError(f"speaker: command {p.command[0]!r} not found on PATH")
        if p.file and not Path(p.file).parent.is_dir():
            raise ConfigError(f"speaker: no directory for {p.file}")

    def apply(self, command: ActuatorCommand) -> None:
        self.history.append(command)
        self._reap()
        p = self.params
        if not p.command and not p.file:
            self.log.info("speaker_noop", command=command.command, params=dict(command.params))
            return
        if p.file:
            line = json.dumps(
                {
                    "command": command.command,
                    "params": dict(command.params),
                    "expression": command.expression,
                    "t": command.t,
                }
            )
            try:
                with open(p.file, "a", encoding="utf-8") as f:
                    f.write(line + "\n")
            except OSError as exc:
                self.failed("actuator_write_failed", path=p.file, reason=exc.strerror or str(exc))
                return
        if p.command:
            try:
                args = [arg.format(command=command.command, **command.params) for arg in p.command]
            except (KeyError, IndexError, ValueError) as exc:
                self.log.warning(
                    "actuator_command_unsupported",
                    command=command.command,
                    reason=f"template needs {exc}",
                    template=p.command,
                )
                return
            try:
                proc = subprocess.Popen(
                    args, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
                )
            except OSError as exc:
                self.failed("actuator_write_failed", argv=args, reason=exc.strerror or str(exc))
                return
            self.running.append((time.monotonic(), proc))
        self.ok()

    def _reap(self) -> None:
        now, alive = time.monotonic(), []
        for started, proc in self.running:
            if proc.poll() is not None:
                if proc.returncode != 0:
                    self.log.warning("speaker_command_failed", argv=proc.args, returncode=proc.returncode)
            elif now - started > self.params.timeout:
                proc.kill()
                proc.wait()
                self.log.warning("speaker_command_killed", argv=proc.args, timeout=self.params.timeout)
            else:
                alive.append((started, proc))
        self.running = alive

    def close(self) -> None:
        for _, proc in self.running:
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(timeout=1.0)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
        self.running = []
