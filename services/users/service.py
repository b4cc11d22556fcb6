"""The user profiles service: the bus shell around :mod:`.profiles`."""

from __future__ import annotations

from dataclasses import dataclass

from pydantic import BaseModel, ConfigDict, Field

from minibus.bus import Policy
from minibus.errors import ConfigError
from minibus.config.paths import resolve  # config/users of the working directory, else of the source tree
from minibus.bus.schemas import CameraReading, Tick, UserProfile
from minibus.service import Phase, Service, Sub

from .logic import ProfileBook, load_profiles


@dataclass(frozen=True)
class ProfilesSettings:
    """What the user profiles take from the robot spec: the stimuli (sorted: a profile's
    ``β`` keys), ``users.default_beta``, and the presence devices (cameras) whose
    readings name the user."""

    stimuli: tuple[str, ...]
    default_beta: float
    cameras: tuple[str, ...]


class ProfilesParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    directory: str = Field("config/users", description="profiles directory (relative to the repo root, or absolute)")
    anonymous_id: str = Field("guest", pattern=r"^[a-z][a-z0-9_]*$",
                              description="user id of a present but unrecognised user")


class UserProfiles(Service):
    """User profiles (the paper's user-adaptive system): the current user's preferences β.

    Purpose: knows every user's preferences ``β`` per stimulus (one YAML file per user
    in ``directory``) and tells the dopamine engine whose they are right now.

    Subscribes: ``sensor/<device>`` of the robot's presence devices (the camera; LATEST:
    who is in front of Mini now); clock ticks of its phase (PERCEIVE, stepped). The
    stimuli and ``default_beta`` (the β of a stimulus a profile leaves out, and of unknown
    users) come from the robot spec (``users.default_beta``).

    Publishes: ``user/profile`` ``UserProfile`` once on start (nobody: ``user_id=None``,
    empty β) and then on its phase tick whenever the user changed; not every step.

    State: the loaded profiles, the latest camera reading, the user last published.

    Failure behaviour: the profiles are read on start; a missing directory, an
    unreadable or invalid file (unknown stimulus, β outside [0, 10], duplicate id) is a
    ``ConfigError`` naming the file, and the service does not start. An unknown user id
    gets the default profile (``default_beta`` everywhere), logged once per id
    (``unknown_user``).
    """

    Params = ProfilesParams
    Settings = ProfilesSettings
    stepped = True
    phase = Phase.PERCEIVE

    @classmethod
    def narrow(cls, spec, params: ProfilesParams) -> ProfilesSettings:
        model = spec.require_model()
        return ProfilesSettings(stimuli=tuple(sorted(model.stimulus_names)), default_beta=model.users.default_beta,
                                cameras=tuple(spec.presence_devices))

    def __init__(self, ctx) -> None:
        super().__init__(ctx)
        self.directory = resolve(self.params.directory)
        s = self.settings
        self.stimuli, self.default_beta, self.cameras = s.stimuli, s.default_beta, list(s.cameras)
        self.book: ProfileBook | None = None
        self.camera: CameraReading | None = None
        self.current: tuple[str | None, dict[str, float]] = (None, {})

    @classmethod
    def config_problems(cls, params: ProfilesParams, spec) -> list[tuple[str, str]]:
        model = spec.model
        if model is None:
            return []
        try:
            load_profiles(resolve(params.directory), model.stimulus_names, model.users.default_beta)
        except ConfigError as exc:
            return [("directory", str(exc))]
        return []

    def publications(self) -> list[str]:
        return [self.keys.user_profile()]

    def subscriptions(self) -> list[Sub]:
        return [Sub(self.keys.sensor(device), CameraReading, self.on_camera, Policy.LATEST) for device in self.cameras]

    async def on_start(self) -> None:
        profiles = load_profiles(self.directory, self.stimuli, self.default_beta)
        self.book = ProfileBook(profiles, self.stimuli, self.default_beta, self.params.anonymous_id)
        self.log.info("profiles_loaded", directory=str(self.directory), users=sorted(profiles))
        self._publish(0.0)

    def on_camera(self, msg: CameraReading) -> None:
        self.camera = msg

    def on_tick(self, tick: Tick) -> None:
        cam = self.camera
        known = set(self.book.unknown)
        now = self.book.current(cam.user_present, cam.user_id) if cam else (None, {})
        for uid in sorted(self.book.unknown - known):
            self.log.warning("unknown_user", user_id=uid, default_beta=self.default_beta)
        if now != self.current:
            self.current = now
            self._publish(tick.t)

    def _publish(self, t: float) -> None:
        uid, beta = self.current
        self.publish(self.keys.user_profile(), UserProfile(user_id=uid, beta=beta, t=t))
        self.log.info("user_changed", user_id=uid)
