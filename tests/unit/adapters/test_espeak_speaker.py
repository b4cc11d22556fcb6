"""EspeakSpeaker: Mini's ask rendered to a WAV by espeak-ng and measured with ``wave``;
silence renders nothing; text is data, never an option; a newer command interrupts."""

from __future__ import annotations

import shutil
import stat
import wave

import numpy as np
import pytest

from hardware_adapters.real.espeak import EspeakSpeaker
from minibus.bus.schemas import ActuatorCommand
from minibus.config.runtime import REPO_ROOT, read_yaml
from minibus.errors import ConfigError
from minibus.testing import poll_until

ASKS = {p["name"]: p["ask"] for p in read_yaml(REPO_ROOT / "config" / "robot.yaml")["processes"]}
espeak = pytest.mark.skipif(shutil.which("espeak-ng") is None, reason="needs espeak-ng (apt-get install espeak-ng)")


def say(text: str, expression: str = "ask_for_broccoli") -> ActuatorCommand:
    return ActuatorCommand(kind="speaker", command="say", params={"text": text}, expression=expression)


def measure(path) -> tuple[float, float]:
    """Seconds of audio in the WAV at ``path``, and the RMS of its samples (0..1)."""
    with wave.open(str(path)) as w:
        assert (w.getnchannels(), w.getsampwidth()) == (1, 2)
        frames = np.frombuffer(w.readframes(w.getnframes()), dtype="<i2").astype(float) / 32768
        return w.getnframes() / w.getframerate(), float(np.sqrt(np.mean(frames**2))) if len(frames) else 0.0


@espeak
def test_the_ask_renders_to_speech_of_a_plausible_length_and_silence_to_none(tmp_path):
    speaker = EspeakSpeaker({"wav_dir": str(tmp_path), "speed": 160})
    speaker.open()
    try:
        speaker.apply(say(ASKS["feeding"]))  # "I'm hungry, can I have some broccoli?"
        speaker.wait()
        speaker.apply(ActuatorCommand(kind="speaker", command="silence"))
        speaker.apply(say("   "))  # nothing to say
    finally:
        speaker.close()
    assert speaker.failures == 0 and speaker.said == 1
    (wav,) = sorted(tmp_path.glob("*.wav"))
    seconds, rms = measure(wav)
    # 7 words at 160 words a minute: about 2.6 s; speech, not silence
    assert 1.5 < seconds < 5.0 and rms > 0.02, (seconds, rms)


@espeak
def test_a_text_like_an_option_is_spoken_not_obeyed(tmp_path):
    speaker = EspeakSpeaker({"wav_dir": str(tmp_path)})
    speaker.open()
    speaker.apply(say(f"-w {tmp_path / 'evil.wav'} --version"))
    speaker.wait()
    speaker.close()
    assert not (tmp_path / "evil.wav").exists() and speaker.failures == 0
    (wav,) = speaker.wavs
    assert measure(wav)[0] > 1.0  # it said the words


def test_a_newer_command_interrupts_the_utterance_still_running(tmp_path):
    fake = tmp_path / "fake-espeak"  # reads its text, then speaks for a long time
    fake.write_text(f'#!/bin/sh\ncat >> "{tmp_path}/said"\nexec sleep 60\n')
    fake.chmod(fake.stat().st_mode | stat.S_IEXEC)
    speaker = EspeakSpeaker({"program": str(fake)})
    speaker.open()
    try:
        speaker.apply(say("I'm bored, will you play with me?", "ask_for_user"))
        first = speaker.speaking
        poll_until(
            lambda: (tmp_path / "said").exists() and "bored" in (tmp_path / "said").read_text(),
            10,
            "the first text read: Mini is speaking",
        )
        speaker.apply(say("Ouch!", "hit"))  # a higher-priority expression took the speaker
        poll_until(lambda: first.poll() is not None, 10, "the first utterance stopped")
        assert first.returncode == -15 and speaker.interrupted == 1 and speaker.speaking.poll() is None
        assert "--stdin" in first.args and "Ouch!" not in " ".join(speaker.speaking.args)
        poll_until(
            lambda: (tmp_path / "said").exists() and "Ouch!" in (tmp_path / "said").read_text(),
            10,
            "the second text written to the program's stdin",
        )
        second = speaker.speaking
        speaker.apply(ActuatorCommand(kind="speaker", command="play_sound", params={"sound": "snore"}))
        poll_until(lambda: second.poll() is not None, 10, "silenced by a sound it cannot play")
        assert speaker.interrupted == 2 and speaker.speaking is None
    finally:
        speaker.close()
    assert (tmp_path / "said").read_text().splitlines() == ["I'm bored, will you play with me?", "Ouch!"]


def test_a_missing_program_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="'no-such-espeak' not found on PATH"):
        EspeakSpeaker({"program": "no-such-espeak"}).open()
    with pytest.raises(ConfigError, match="no directory"):
        EspeakSpeaker({"program": "sh", "wav_dir": str(tmp_path / "none")}).open()
