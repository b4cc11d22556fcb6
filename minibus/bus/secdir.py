"""A security directory on disk, as a session and the router read it.

:class:`SecurityDir` loads what ``minibus security init`` made (``security.json``, the
CA, one certificate and key or one password per identity, ``acl.json5``) and builds the
Zenoh config entries of a service's session (:meth:`SecurityDir.session_entries`) or of
the router (:meth:`SecurityDir.router_entries`). A missing or unreadable file is a
:class:`~minibus.errors.ConfigError` that says how to make it. Making the directory and
deriving the ACL live in :mod:`minibus.run.security`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from minibus.errors import ConfigError

MANIFEST = "security.json"
ROUTER, SUPERVISOR, OPERATOR = "router", "supervisor", "operator"
RESERVED = (ROUTER, SUPERVISOR, OPERATOR)
Auth = Literal["mtls", "usrpwd"]


def read_acl(path: Path) -> dict[str, Any]:
    """The ``access_control`` section of an ``acl.json5`` written by :func:`acl_text`."""
    try:
        text = "\n".join(line for line in path.read_text().splitlines() if not line.lstrip().startswith("//"))
        acl: dict[str, Any] = json.loads(text)["access_control"]
        return acl
    except (OSError, ValueError, KeyError) as exc:
        raise ConfigError(f"{path}: not an acl.json5 written by `minibus security init` ({exc})") from None


# -- the security directory ---------------------------------------------------------------


@dataclass
class SecurityDir:
    """A security directory made by :func:`init`; builds the Zenoh entries of each role."""

    path: Path
    auth: Auth
    robot_id: str
    identities: list[str]

    @classmethod
    def load(cls, path: str | Path) -> SecurityDir:
        path = Path(path)
        try:
            data = json.loads((path / MANIFEST).read_text())
            return cls(path.resolve(), data["auth"], data["robot_id"], list(data["identities"]))
        except FileNotFoundError:
            raise ConfigError(
                f"security directory {path}: no {MANIFEST} (make one with `minibus security init DIR`)"
            ) from None
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise ConfigError(f"security directory {path}: unreadable {MANIFEST} ({exc})") from None

    @property
    def ca(self) -> Path:
        return self.path / "ca.pem"

    def cert(self, identity: str) -> Path:
        return self.path / "certs" / f"{identity}.pem"

    def key(self, identity: str) -> Path:
        return self.path / "certs" / f"{identity}-key.pem"

    def password_file(self, identity: str) -> Path:
        return self.path / "passwords" / identity

    @property
    def dictionary(self) -> Path:
        return self.path / "router-passwords.txt"

    def _need(self, *files: Path) -> None:
        for f in files:
            if not f.is_file():
                raise ConfigError(
                    f"security directory {self.path}: {f.relative_to(self.path)} is missing "
                    "(run `minibus security init` again)"
                )

    def secure_endpoint(self, endpoint: str) -> str:
        """``tcp/HOST:PORT`` becomes ``tls/HOST:PORT`` with mutual TLS; others stay."""
        if self.auth == "mtls" and endpoint.startswith("tcp/"):
            return "tls/" + endpoint[len("tcp/") :]
        return endpoint

    def session_entries(self, identity: str) -> dict[str, Any]:
        """Zenoh config entries (path -> value) of a client session presenting ``identity``."""
        if identity not in self.identities:
            raise ConfigError(
                f"security directory {self.path} has no identity {identity!r} "
                f"(run `minibus security init` again for this config)"
            )
        if self.auth == "usrpwd":
            self._need(self.password_file(identity))
            return {
                "transport/auth/usrpwd/user": identity,
                "transport/auth/usrpwd/password": self.password_file(identity).read_text().strip(),
            }
        self._need(self.ca, self.cert(identity), self.key(identity))
        return {
            "transport/link/tls/root_ca_certificate": str(self.ca),
            "transport/link/tls/enable_mtls": True,
            "transport/link/tls/connect_certificate": str(self.cert(identity)),
            "transport/link/tls/connect_private_key": str(self.key(identity)),
            "transport/link/tls/verify_name_on_connect": True,
        }

    def router_entries(self) -> dict[str, Any]:
        """Zenoh config entries of the robot's router: authentication and access control."""
        entries: dict[str, Any]
        if self.auth == "usrpwd":
            self._need(self.dictionary)
            entries = {"transport/auth/usrpwd/dictionary_file": str(self.dictionary)}
        else:
            self._need(self.ca, self.cert(ROUTER), self.key(ROUTER))
            entries = {
                "transport/link/tls/root_ca_certificate": str(self.ca),
                "transport/link/tls/enable_mtls": True,
                "transport/link/tls/listen_certificate": str(self.cert(ROUTER)),
                "transport/link/tls/listen_private_key": str(self.key(ROUTER)),
                # the router connects to other routers (bus.connect) as itself
                "transport/link/tls/connect_certificate": str(self.cert(ROUTER)),
                "transport/link/tls/connect_private_key": str(self.key(ROUTER)),
            }
        entries["access_control"] = read_acl(self.path / "acl.json5")
        return entries
