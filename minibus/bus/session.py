"""Zenoh sessions from the ``bus:`` config section.

:class:`BusSettings` selects one of three modes: ``embedded`` (default: the supervisor
runs a Zenoh router on ``endpoint`` and every service connects to it as a client),
``client`` (an external router at ``connect``) or ``peer`` (explicit ``listen`` and
``connect``). Multicast scouting is off unless asked for. With ``security`` every
endpoint is TLS and each session presents its identity's certificate
(:mod:`minibus.bus.secdir`). :func:`open_session` opens a session for a service or the
router; a config the router alone may carry on a service's session is refused
(ValueError), an unreachable router is a :class:`~minibus.errors.UserError`.
"""

from __future__ import annotations

import json
from typing import Any, Literal

import zenoh
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from minibus.errors import UserError

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
MAX_REPLY = 1 << 20  #: bytes of a query reply a bus without ``max_payload`` (a tool's) still decodes
#: Zenoh config paths that only a router may carry: on a service's session they would make
#: it deny, or demand, what its router does not (a silent deadlock of the whole robot).
ROUTER_ONLY = (
    "access_control",
    "transport/auth/usrpwd/dictionary_file",
    "transport/link/tls/listen_certificate",
    "transport/link/tls/listen_private_key",
)


# -- settings and sessions --------------------------------------------------------------


class BusSettings(BaseModel):
    """How a process joins the Zenoh network (the ``bus:`` config section)."""

    model_config = ConfigDict(extra="forbid")

    mode: Literal["embedded", "client", "peer"] = "embedded"
    endpoint: str = Field(DEFAULT_ENDPOINT, description="the embedded router's listen endpoint")
    connect: list[str] = Field(default_factory=list, description="routers/peers to connect to")
    listen: list[str] = Field(default_factory=list, description="endpoints a peer listens on")
    multicast_scouting: bool = False
    zenoh: dict[str, Any] = Field(
        default_factory=dict,
        description="extra Zenoh config entries of the service and tool sessions, path -> value",
    )
    router_zenoh: dict[str, Any] = Field(
        default_factory=dict,
        description="extra Zenoh config entries of the embedded router only (access_control, auth, ...)",
    )
    security: str | None = Field(
        None,
        description="a directory made by `minibus security init`: mutual TLS (or user/password) "
        "and the router's access control; tcp/ endpoints become tls/",
    )

    @field_validator("zenoh")
    @classmethod
    def _no_router_entries(cls, value: dict[str, Any]) -> dict[str, Any]:
        for path in value:
            for prefix in ROUTER_ONLY:
                if path == prefix or path.startswith(prefix + "/"):
                    raise ValueError(
                        f"{path!r} configures the router, not the services' sessions "
                        f"(where it would cut every service off the bus): put it in "
                        f"bus.router_zenoh, or use bus.security"
                    )
        return value

    @model_validator(mode="after")
    def _secure_endpoints(self) -> BusSettings:
        if self.security is not None:
            from minibus.bus.secdir import SecurityDir

            sec = SecurityDir.load(self.security)
            self.security = str(sec.path)  # absolute: children and tools resolve it alike
            self.endpoint = sec.secure_endpoint(self.endpoint)
            self.connect = [sec.secure_endpoint(e) for e in self.connect]
            self.listen = [sec.secure_endpoint(e) for e in self.listen]
        return self

    @field_validator("endpoint", "connect", "listen")
    @classmethod
    def _endpoints(cls, value: str | list[str]) -> str | list[str]:
        for ep in [value] if isinstance(value, str) else value:
            if "/" not in ep or not ep.split("/", 1)[1]:
                raise ValueError(f"endpoint {ep!r} is not of the form proto/address:port")
        return value

    def connect_endpoints(self) -> list[str]:
        """Where a service of this robot connects."""
        if self.mode == "embedded":
            return self.connect or [self.endpoint]
        return list(self.connect)


def zenoh_config(
    settings: BusSettings, role: Literal["router", "service"] = "service", identity: str | None = None
) -> zenoh.Config:
    """Build the ``zenoh.Config`` for a router (the supervisor's) or a service session.

    ``settings.zenoh`` applies to service sessions only, ``settings.router_zenoh`` to the
    router only. With ``settings.security`` the session presents ``identity`` (a service
    name, ``supervisor`` or ``operator``; see :mod:`minibus.run.security`)."""
    secured: dict[str, Any] = {}
    if settings.security is not None:
        from minibus.bus.secdir import SecurityDir

        sec = SecurityDir.load(settings.security)
        if role == "router":
            secured = sec.router_entries()
        elif identity is None:
            raise ValueError("a session of a secured bus needs an identity")
        else:
            secured = sec.session_entries(identity)
    conf = zenoh.Config()
    if role == "router":
        conf.insert_json5("mode", '"router"')
        conf.insert_json5("listen/endpoints", json.dumps([settings.endpoint, *settings.listen]))
        if settings.connect:
            conf.insert_json5("connect/endpoints", json.dumps(settings.connect))
    elif settings.mode == "peer":
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("listen/endpoints", json.dumps(settings.listen))
        conf.insert_json5("connect/endpoints", json.dumps(settings.connect))
    else:
        conf.insert_json5("mode", '"client"')
        conf.insert_json5("connect/endpoints", json.dumps(settings.connect_endpoints()))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(settings.multicast_scouting))
    if not settings.multicast_scouting:  # nothing to wait for: open at once, not after 0.5 s
        conf.insert_json5("scouting/delay", "0")
    extra = settings.router_zenoh if role == "router" else settings.zenoh
    for path, value in {**secured, **extra}.items():
        try:
            conf.insert_json5(path, json.dumps(value))
        except zenoh.ZError as exc:
            where = (
                "bus.router_zenoh"
                if path in extra and role == "router"
                else "bus.zenoh"
                if path in extra
                else f"bus.security {settings.security}"
            )
            raise UserError(f"{where}: invalid Zenoh entry {path!r}: {str(exc).split(' at /', 1)[0]}") from None
    return conf


def open_session(
    settings: BusSettings, role: Literal["router", "service"] = "service", identity: str | None = None
) -> zenoh.Session:
    """Open a Zenoh session; an unreachable router or a busy port is a :class:`UserError`.

    With security on, a router that refuses the session (no certificate, another CA, a
    wrong password) looks the same as no router: the message says both."""
    try:
        return zenoh.open(zenoh_config(settings, role, identity))
    except zenoh.ZError as exc:
        text = str(exc).split(" at /", 1)[0]
        if settings.security is not None and role != "router":
            where = ", ".join(settings.connect_endpoints() or settings.listen) or "(no endpoint)"
            raise UserError(
                f"no Zenoh router reachable at {where} that accepts identity {identity!r} of "
                f"{settings.security} ({text}); is it running, with this security directory?"
            ) from None
        if role == "router":
            raise UserError(
                f"cannot start the embedded Zenoh router on {settings.endpoint} ({text}); "
                "is another `minibus up` running? choose another bus.endpoint"
            ) from None
        where = ", ".join(settings.connect_endpoints() or settings.listen) or "(no endpoint)"
        raise UserError(
            f"no Zenoh router reachable at {where} ({text}); is it running? "
            "(`minibus up` embeds one; --connect ENDPOINT picks another)"
        ) from None
