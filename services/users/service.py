"""The user profiles service: the bus shell around :mod:`.profiles`."""

from __future__ import annotations

from pydantic import Field

from minibus.bus.schemas import CameraReading, Tick, UserProfile
from minibus.config.paths import resolve  # config/users of the working directory, else of the source tree
from minibus.errors import ConfigError
from minibus.service import Phase, Pub, QoS, Service, ServiceConfig, Sub, derived

from .logic import ProfileBook, load_profiles


class ProfilesConfig(ServiceConfig):
    directory: str = Field("config/users", description="profiles directory (relative to the repo root, or absolute)")
    anonymous_id: str = Field(
        "guest", pattern=r"^[a-z][a-z0-9_]*$", description="user id of a present but unrecognised user"
    )
    #: the stimuli (sorted: a profile's β keys), ``users.default_beta``, and the presence
    #: devices (cameras) whose readings name the user
    stimuli: tuple[str, ...] = derived((), "the stimuli, sorted")
    default_beta: float = derived(1.0, "users.default_beta")
    cameras: tuple[str, ...] = derived((), "the presence devices")

    @classmethod
    def from_spec(cls, spec, params) -> ProfilesConfig:
        config = super().from_spec(spec, params)
        model = spec.require_model()
        try:  # the profiles name stimuli of the robot: checked at load
            load_profiles(resolve(config.directory), model.stimulus_names, model.users.default_beta)
        except ConfigError as exc:
            raise ValueError("directory", str(exc)) from None
        return config.model_copy(
            update={
                "stimuli": tuple(sorted(model.stimulus_names)),
                "default_beta": model.users.default_beta,
                "cameras": tuple(spec.presence_devices),
            }
        )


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

    Config = ProfilesConfig
    phase = Phase.PERCEIVE

    def __init__(self, ctx) -> None:
        super().__init__(ctx)
        self.directory = resolve(self.config.directory)
        s = self.config
        self.stimuli, self.default_beta, self.cameras = s.stimuli, s.default_beta, list(s.cameras)
        self.book: ProfileBook | None = None
        self.camera: CameraReading | None = None
        self.current: tuple[str | None, dict[str, float]] = (None, {})

    def publications(self) -> list[Pub]:
        return [Pub(self.keys.user_profile(), UserProfile)]

    def subscriptions(self) -> list[Sub]:
        return [Sub(self.keys.sensor(device), CameraReading, self.on_camera, QoS.SENSOR) for device in self.cameras]

    async def on_start(self) -> None:
        profiles = load_profiles(self.directory, self.stimuli, self.default_beta)
        self.book = ProfileBook(profiles, self.stimuli, self.default_beta, self.config.anonymous_id)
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
