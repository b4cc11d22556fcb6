"""User profiles' pure logic: load per-user preferences ``β`` and pick the current one.

No bus here. A profile is one YAML file per user under a directory (``config/users/``)::

    {user_id: ana, name: Ana, beta: {broccoli: 1.5, water: 1.0, user: 1.2, lights_off: 1.0}}

:func:`load_profiles` validates every file (a stimulus the robot does not know, a
``β`` outside ``[0, 10]``, a duplicate ``user_id`` or a missing directory is a
``ConfigError`` naming the file); :class:`ProfileBook` answers the profile of a camera
reading, filling a stimulus a profile leaves out with ``default_beta``.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from minibus.errors import ConfigError, format_validation_error


class ProfileFile(BaseModel):
    model_config = ConfigDict(extra="forbid")

    user_id: str = Field(pattern=r"^[a-z][a-z0-9_]*$", max_length=64)
    name: str = ""
    beta: dict[str, float] = Field(default_factory=dict)


@dataclass(frozen=True)
class Profile:
    user_id: str
    name: str
    beta: dict[str, float]
    path: Path | None = None


def load_profiles(directory: Path, stimuli: Iterable[str], default_beta: float = 1.0) -> dict[str, Profile]:
    """Every ``*.yaml`` / ``*.yml`` profile of ``directory``, by user id; β complete for ``stimuli``."""
    stimuli = sorted(stimuli)
    if not directory.is_dir():
        raise ConfigError(f"user profiles directory {directory} does not exist")
    profiles: dict[str, Profile] = {}
    for path in sorted(p for p in directory.iterdir() if p.suffix in (".yaml", ".yml") and p.is_file()):
        try:
            raw = yaml.safe_load(path.read_text())
        except (OSError, yaml.YAMLError) as exc:
            raise ConfigError(f"user profile {path}: cannot read: {exc}") from None
        try:
            pf = ProfileFile.model_validate(raw)
        except ValidationError as exc:
            raise ConfigError(f"user profile {path}: {format_validation_error(exc, first=True)}") from None
        unknown = sorted(set(pf.beta) - set(stimuli))
        if unknown:
            raise ConfigError(f"user profile {path}: unknown stimulus {unknown[0]!r}; known: {stimuli}")
        bad = sorted(k for k, v in pf.beta.items() if not 0 <= v <= 10)
        if bad:
            raise ConfigError(f"user profile {path}: beta of {bad[0]!r} must be in [0, 10]")
        if pf.user_id in profiles:
            raise ConfigError(
                f"user profile {path}: user_id {pf.user_id!r} already defined in {profiles[pf.user_id].path}"
            )
        beta = {s: float(pf.beta.get(s, default_beta)) for s in stimuli}
        profiles[pf.user_id] = Profile(pf.user_id, pf.name or pf.user_id, beta, path)
    return profiles


@dataclass
class ProfileBook:
    """The loaded profiles and the default one; :meth:`current` maps a camera reading.

    Nobody present: ``(None, {})``. A present user with a profile: theirs. A present
    user without one (unknown id, or not recognised: ``anonymous_id``): the default
    profile (``default_beta`` for every stimulus); ``unknown`` collects those ids so the
    caller can log each once.
    """

    profiles: dict[str, Profile]
    stimuli: tuple[str, ...]
    default_beta: float = 1.0
    anonymous_id: str = "guest"
    unknown: set[str] = field(default_factory=set)

    def current(self, user_present: bool, user_id: str | None) -> tuple[str | None, dict[str, float]]:
        if not user_present:
            return None, {}
        uid = user_id or self.anonymous_id
        profile = self.profiles.get(uid)
        if profile is None:
            if len(self.unknown) < 64:  # invented user ids must not grow memory
                self.unknown.add(uid)
            return uid, {s: self.default_beta for s in sorted(self.stimuli)}
        return uid, dict(profile.beta)
