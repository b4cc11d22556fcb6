"""A new sensor adapter: a sound-level meter, mock and real behind one interface (sound.py)."""

from examples.adapter.sound import FileSoundLevel, SignalSoundLevel, SoundLevelSensor

__all__ = ["FileSoundLevel", "SignalSoundLevel", "SoundLevelSensor"]
