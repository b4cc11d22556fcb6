"""Speaker: Mini says its asks and expressions through espeak-ng (Debian's ``espeak-ng``).

A ``say`` command speaks its ``text`` param: ``espeak-ng -v VOICE -s SPEED -p PITCH -a
AMPLITUDE --stdin``, the text written to its standard input, never on its command line
(a text starting with ``-`` is still only words). With ``wav_dir`` each utterance is
rendered to ``<wav_dir>/<n>-say.wav`` (``-w``) instead of played: tests, or a sound
daemon. Every command that reaches the speaker won it from the expression manager, so a
new one interrupts the utterance still running (SIGTERM); ``silence`` and ``stop`` only
do that, and commands with no words (``play_sound``, ``play_music``) stop the speech and
are logged once each (``speaker_unsupported``). The program is checked at ``open()`` (a
ConfigError if it is not on PATH); one that fails or cannot start is counted in
``failures``. ``apply`` never waits for speech.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field

from hardware_adapters.base import ActuatorAdapter
from minibus.bus.schemas import ActuatorCommand
from minibus.errors import ConfigError

SPEAK = {"say"}
QUIET = {"silence", "stop"}


class EspeakSpeakerParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    program: str = Field("espeak-ng", description="the espeak-ng executable (apt-get install espeak-ng)")
    voice: str = Field("en", pattern=r"^[A-Za-z0-9_+\-/]+$", description="espeak-ng -v")
    speed: int = Field(160, ge=80, le=450, description="words a minute (-s)")
    pitch: int = Field(50, ge=0, le=99, description="-p")
    amplitude: int = Field(100, ge=0, le=200, description="-a")
    max_chars: int = Field(500, ge=1, description="longer texts are cut")
    wav_dir: str | None = Field(None, description="render each utterance to a WAV file here instead of playing it")


class EspeakSpeaker(ActuatorAdapter):
    """Speaks ``say`` commands with espeak-ng, one utterance at a time, the newest winning."""

    Params = EspeakSpeakerParams
    kind = "speaker"

    def __init__(self, params=None, *, log=None) -> None:
        super().__init__(params, log=log)
        self.speaking: subprocess.Popen | None = None
        self.stopping: list[subprocess.Popen] = []  # interrupted, not yet reaped
        self.said = 0  #: utterances started
        self.interrupted = 0  #: utterances cut short by a newer command
        self.wavs: list[Path] = []  #: the files rendered (with wav_dir)
        self._unsupported: set[str] = set()

    def open(self) -> None:
        p = self.params
        if shutil.which(p.program) is None:
            raise ConfigError(f"speaker: {p.program!r} not found on PATH (apt-get install espeak-ng; docs/hardware.md)")
        if p.wav_dir is not None and not Path(p.wav_dir).is_dir():
            raise ConfigError(f"speaker: no directory {p.wav_dir} for the WAV files")

    def argv(self, wav: Path | None = None) -> list[str]:
        p = self.params
        argv = [p.program, "-v", p.voice, "-s", str(p.speed), "-p", str(p.pitch), "-a", str(p.amplitude)]
        if wav is not None:
            argv += ["-w", str(wav)]
        return argv + ["--stdin"]

    def apply(self, command: ActuatorCommand) -> None:
        self.history.append(command)
        self._reap()
        self._interrupt()
        if command.command in QUIET:
            return
        if command.command not in SPEAK:
            if command.command not in self._unsupported:
                self._unsupported.add(command.command)
                self.log.info("speaker_unsupported", command=command.command, reason="espeak-ng only speaks")
            return
        text = " ".join(str(command.params.get("text", "")).split())[: self.params.max_chars]
        if not text:
            return
        wav = None
        if self.params.wav_dir is not None:
            wav = Path(self.params.wav_dir) / f"{self.said:04d}-{command.command}.wav"
        try:
            proc = subprocess.Popen(
                self.argv(wav), stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
            )
            proc.stdin.write(text.encode("utf-8") + b"\n")  # bounded (max_chars): fits the pipe
            proc.stdin.close()
        except OSError as exc:
            self.failed("actuator_write_failed", argv=self.argv(wav), reason=exc.strerror or str(exc))
            return
        self.speaking, self.said = proc, self.said + 1
        if wav is not None:
            self.wavs.append(wav)
        self.ok()

    def _interrupt(self) -> None:
        proc, self.speaking = self.speaking, None
        if proc is not None and proc.poll() is None:
            proc.terminate()
            self.interrupted += 1
            self.stopping.append(proc)

    def _reap(self) -> None:
        if self.speaking is not None and self.speaking.poll() is not None:
            if self.speaking.returncode != 0:
                self.failed(
                    "actuator_write_failed", argv=self.speaking.args, reason=f"exit status {self.speaking.returncode}"
                )
            self.speaking = None
        self.stopping = [proc for proc in self.stopping if proc.poll() is None]

    def wait(self, timeout: float = 30.0) -> None:
        """Wait until the utterance running now is over (tests; never called by the service)."""
        if self.speaking is not None:
            self.speaking.wait(timeout=timeout)
        self._reap()

    def close(self) -> None:
        self._interrupt()
        for proc in self.stopping:
            try:
                proc.wait(timeout=1.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        self.stopping = []
