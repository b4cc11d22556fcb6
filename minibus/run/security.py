"""Who may join the robot's bus and what each may do there: ``minibus security init DIR``.

A *security directory* holds one identity per service of a robot config, plus ``router``,
``supervisor`` (the clock and the run summary) and ``operator`` (a person's CLI), and the
router's access control, derived from what every service declares
(:meth:`minibus.service.Service.topics`): a service puts only on the keys it publishes and
reads only those it subscribes to; the supervisor puts ticks and reads everything; the
operator reads everything and puts only ``stimulus/*``, ``feedback``, ``sensor/*`` and
``mock/*``. Authentication is ``mtls`` (a CA, EC P-256, signs one certificate per
identity; ``tls/`` endpoints) or ``usrpwd`` (Zenoh's user/password, plain ``tcp/``).

:func:`init` writes ``security.json``, ``acl.json5``, ``router.json5`` (a ``zenohd``
config), the CA, and per identity a certificate and key or a password (secrets ``0600``);
run again, it keeps the CA and identities and adds what is missing. :func:`check` loads
a directory for a config, or raises a ``ConfigError`` naming what to re-run (docs/security.md).
"""

from __future__ import annotations

import datetime
import ipaddress
import json
import os
import secrets
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from minibus.bus.keys import Keys
from minibus.bus.secdir import MANIFEST, OPERATOR, RESERVED, ROUTER, SUPERVISOR, Auth, SecurityDir, read_acl
from minibus.errors import ConfigError, UserError

CERT_DAYS = 825  # about two years and three months: the longest lifetime common TLS stacks accept
CA_DAYS = 3650


# -- the rights of each identity (pure) --------------------------------------------------


@dataclass
class Rights:
    """What one identity may do on the router, as key expressions per kind of message."""

    put: list[str] = field(default_factory=list)
    subscribe: list[str] = field(default_factory=list)
    queryable: list[str] = field(default_factory=list)
    query: list[str] = field(default_factory=list)
    token: list[str] = field(default_factory=list)
    liveliness: list[str] = field(default_factory=list)  # liveliness subscribers and gets

    def rules(self, identity: str, robot: str) -> list[dict[str, Any]]:
        """Zenoh ACL rules (allow) granting these rights; ``ingress`` is what the identity
        sends to the router, ``egress`` what the router sends to it; ``robot`` is the key
        expression of every key of the robot (``mini/<robot_id>/**``)."""
        out = []

        def rule(kind: str, flow: str, messages: list[str], keys: list[str]) -> None:
            if keys:
                out.append(
                    {
                        "id": f"{identity}-{kind}",
                        "permission": "allow",
                        "flows": [flow],
                        "messages": messages,
                        "key_exprs": _unique(keys),
                    }
                )

        # a right to receive is never a right to send: each flow has its own rule
        rule("put", "ingress", ["put", "delete"], self.put)
        # a declared publisher sends only while it knows of a matching subscriber, and a
        # subscriber's key may be wider than the publisher's (clock/ack/* for clock/ack/x):
        # declarations of the robot's subscribers reach every publisher (names, no data)
        rule("audience", "egress", ["declare_subscriber"], [robot] if self.put else [])
        rule("subscribe", "ingress", ["declare_subscriber"], self.subscribe)
        rule("receive", "egress", ["put", "delete"], self.subscribe)
        rule("answer", "ingress", ["declare_queryable", "reply"], self.queryable)
        # a query's key may be wider than the queryable's (health/* for health/x); the
        # queryable answers on its own key only, which "answer" checks
        rule("queried", "egress", ["query"], [robot] if self.queryable else [])
        rule("ask", "ingress", ["query"], self.query)
        rule("askable", "egress", ["declare_queryable"], [robot] if self.query else [])
        rule("answered", "egress", ["reply"], self.query)
        rule("token", "ingress", ["liveliness_token"], self.token)
        rule("watch", "ingress", ["declare_liveliness_subscriber", "liveliness_query"], self.liveliness)
        rule("watched", "egress", ["liveliness_token", "reply"], self.liveliness)
        return out


def _unique(items: Iterable[str]) -> list[str]:
    return list(dict.fromkeys(items))


def operator_rights(keys: Keys) -> Rights:
    """A person's CLI: reads everything; injects only stimuli, feedback and sensor readings."""
    return Rights(
        put=[keys.stimulus("*"), keys.feedback(), keys.sensor("*"), keys.mock("*")],
        subscribe=[keys.all()],
        query=[keys.health("*")],
        liveliness=[keys.alive("*")],
    )


def supervisor_rights(keys: Keys, clock_topics) -> Rights:
    """The supervisor's session: the clock (ticks, its health) and the run's summary (reads all)."""
    return Rights(
        put=list(clock_topics.publishes),
        subscribe=[keys.all()],
        queryable=list(clock_topics.queryables),
        query=[keys.health("*")],
        token=list(clock_topics.tokens),
        liveliness=[keys.alive("*")],
    )


def service_rights(topics) -> Rights:
    # ``topics``: a service's Topics (each Pub's key, its health and acknowledgements)
    return Rights(
        put=list(topics.publishes),
        subscribe=list(topics.subscribes),
        queryable=list(topics.queryables),
        token=list(topics.tokens),
    )


def access_control(rights: dict[str, Rights], robot: str, auth: Auth = "mtls") -> dict[str, Any]:
    """The router's ``access_control`` section: deny by default, each identity its rights
    (``robot``: the key expression of all the robot's keys, ``Keys(robot_id).all()``)."""
    field_name = "cert_common_names" if auth == "mtls" else "usernames"
    rules, subjects, policies = [], [], []
    for identity, r in rights.items():
        own = r.rules(identity, robot)
        if not own:
            continue
        rules.extend(own)
        subjects.append({"id": identity, field_name: [identity]})
        policies.append({"id": identity, "rules": [x["id"] for x in own], "subjects": [identity]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def robot_rights(raw: dict[str, Any]) -> tuple[str, dict[str, Rights]]:
    """The robot id and the rights of every identity of a robot config (services built,
    not started: :func:`minibus.run.runner.built_services`)."""
    from minibus.config.spec import spec_of
    from minibus.run.clock import Clock
    from minibus.run.runner import built_services
    from minibus.service import ServiceContext

    robot = spec_of(raw)
    robot_id = robot.runtime.robot_id
    keys = Keys(robot_id)
    for spec in robot.runtime.services:
        if spec.enabled and spec.name in RESERVED:
            raise ConfigError(f"service name {spec.name!r} is reserved for the {spec.name}'s identity; rename it")
    rights = {name: service_rights(service.topics()) for name, service in built_services(robot).items()}
    clock = Clock(ServiceContext.of(Clock, robot, "clock", robot_id=robot_id))
    rights[SUPERVISOR] = supervisor_rights(keys, clock.topics())
    rights[OPERATOR] = operator_rights(keys)
    return robot_id, rights


def acl_text(acl: dict[str, Any], source: str) -> str:
    """``acl.json5``: the section as JSON (valid JSON5) under a comment saying where it came from."""
    head = (
        "// The router's access control, written by `minibus security init` from the services\n"
        f"// declared in {source} (Service.topics): deny by default; each identity (certificate\n"
        "// common name or user name) may put only on the keys it owns, read only what it reads.\n"
        "// Regenerate it (`minibus security init DIR --config ...`) rather than editing it.\n"
    )
    body = {k: v for k, v in acl.items() if k not in ("rules", "subjects", "policies")}
    lines = ["{", '  "access_control": {']
    lines += [f"    {json.dumps(k)}: {json.dumps(v)}," for k, v in body.items()]
    for name in ("rules", "subjects", "policies"):  # one entry a line: readable, diffable
        lines.append(f'    "{name}": [')
        lines += [f"      {json.dumps(item)}," for item in acl[name]]
        if acl[name]:
            lines[-1] = lines[-1].rstrip(",")
        lines.append("    ]" + ("," if name != "policies" else ""))
    lines += ["  }", "}"]
    return head + "\n".join(lines) + "\n"


# -- making one (files, keys, certificates) -----------------------------------------------


def _write_private(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.chmod(path, 0o600)


class _Authority:
    """A CA (EC P-256) that signs leaf certificates; loaded from DIR when it is there."""

    def __init__(self, directory: Path) -> None:
        from cryptography import x509
        from cryptography.hazmat.primitives import hashes, serialization
        from cryptography.hazmat.primitives.asymmetric import ec
        from cryptography.x509.oid import NameOID

        self.x509, self.hashes, self.serialization, self.ec, self.NameOID = x509, hashes, serialization, ec, NameOID
        cert_path, key_path = directory / "ca.pem", directory / "ca-key.pem"
        if cert_path.exists() and key_path.exists():
            try:
                self.cert = x509.load_pem_x509_certificate(cert_path.read_bytes())
                self.key = serialization.load_pem_private_key(key_path.read_bytes(), password=None)
            except ValueError as exc:
                raise UserError(f"{directory}: cannot read the CA ({exc})") from None
            return
        self.key = ec.generate_private_key(ec.SECP256R1())
        name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, f"minibus CA ({directory.name})")])
        now = datetime.datetime.now(datetime.UTC)
        self.cert = (
            x509.CertificateBuilder()
            .subject_name(name)
            .issuer_name(name)
            .public_key(self.key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5))
            .not_valid_after(now + datetime.timedelta(days=CA_DAYS))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(
                x509.KeyUsage(
                    digital_signature=True,
                    key_cert_sign=True,
                    crl_sign=True,
                    content_commitment=False,
                    key_encipherment=False,
                    data_encipherment=False,
                    key_agreement=False,
                    encipher_only=False,
                    decipher_only=False,
                ),
                critical=True,
            )
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(self.key.public_key()), critical=False)
            .sign(self.key, hashes.SHA256())
        )
        cert_path.write_bytes(self.cert.public_bytes(serialization.Encoding.PEM))
        _write_private(key_path, self._pem(self.key))

    def _pem(self, key) -> bytes:
        s = self.serialization
        return key.private_bytes(s.Encoding.PEM, s.PrivateFormat.PKCS8, s.NoEncryption())

    def issue(self, identity: str, cert_path: Path, key_path: Path, hosts: list[str]) -> None:
        """A certificate for ``identity`` (common name), valid as TLS client and server;
        ``hosts`` (DNS names or IP addresses) are the names it is checked against when
        others connect to it (the router's)."""
        x509 = self.x509
        from cryptography.x509.oid import ExtendedKeyUsageOID

        key = self.ec.generate_private_key(self.ec.SECP256R1())
        now = datetime.datetime.now(datetime.UTC)
        names: list[Any] = []
        for host in hosts or [identity]:
            try:
                names.append(x509.IPAddress(ipaddress.ip_address(host)))
            except ValueError:
                names.append(x509.DNSName(host))
        cert = (
            x509.CertificateBuilder()
            .subject_name(x509.Name([x509.NameAttribute(self.NameOID.COMMON_NAME, identity)]))
            .issuer_name(self.cert.subject)
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5))
            .not_valid_after(now + datetime.timedelta(days=CERT_DAYS))
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(
                x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
                critical=False,
            )
            .add_extension(x509.SubjectAlternativeName(names), critical=False)
            .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(self.key.public_key()), critical=False)
            .sign(self.key, self.hashes.SHA256())
        )
        cert_path.parent.mkdir(parents=True, exist_ok=True)
        cert_path.write_bytes(cert.public_bytes(self.serialization.Encoding.PEM))
        _write_private(key_path, self._pem(key))


def router_config_text(sec: SecurityDir, listen: str, root: str | None = None) -> str:
    """``router.json5``: a complete ``zenohd`` configuration for this security directory;
    file paths are under ``root`` (where the router sees DIR; default: DIR itself)."""
    root = (root or str(sec.path)).rstrip("/")
    entries = sec.router_entries()
    conf: dict[str, Any] = {
        "mode": "router",
        "listen": {"endpoints": [listen]},
        "scouting": {"multicast": {"enabled": False}},
        "adminspace": {"permissions": {"read": False, "write": False}},
    }
    for path, value in entries.items():
        if isinstance(value, str) and value.startswith(str(sec.path) + "/"):
            value = root + value[len(str(sec.path)) :]
        node = conf
        *parents, leaf = path.split("/")
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = value
    head = (
        "// zenohd configuration of this robot's router, written by `minibus security init`:\n"
        f"//   zenohd -c {root}/router.json5\n"
        "// authentication ("
        + ("mutual TLS" if sec.auth == "mtls" else "user/password")
        + ") and the access control of acl.json5. Regenerate rather than edit.\n"
    )
    return head + json.dumps(conf, indent=2) + "\n"


def init(
    directory: str | Path,
    raw: dict[str, Any],
    *,
    source: str = "config",
    auth: Auth = "mtls",
    hosts: list[str] | None = None,
    listen: str | None = None,
    root: str | None = None,
) -> SecurityDir:
    """Make (or complete) the security directory of the robot config ``raw``.

    Identities already in ``directory`` (with the same CA) keep their certificate or
    password; missing ones are made; the ACL and ``router.json5`` are written anew. The
    router's certificate names ``hosts`` (default ``localhost`` and ``127.0.0.1``): the
    names services and tools connect to. Returns the loaded directory.
    """
    directory = Path(directory)
    robot_id, rights = robot_rights(raw)
    try:
        directory.mkdir(parents=True, exist_ok=True)
        (directory / "certs").mkdir(exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot create {directory}: {exc.strerror or exc}") from None
    manifest = directory / MANIFEST
    if manifest.exists():
        old = SecurityDir.load(directory)
        if old.auth != auth:
            raise UserError(f"{directory} was made for auth {old.auth}, not {auth}: choose another directory")
    identities = [ROUTER, *rights]
    hosts = hosts or ["localhost", "127.0.0.1"]
    if auth == "mtls":
        ca = _Authority(directory)
        for identity in identities:
            cert, key = directory / "certs" / f"{identity}.pem", directory / "certs" / f"{identity}-key.pem"
            if identity == ROUTER or not (cert.exists() and key.exists()):
                ca.issue(identity, cert, key, hosts if identity == ROUTER else [])
    else:
        lines = []
        for identity in identities[1:]:
            pw_file = directory / "passwords" / identity
            if not pw_file.exists():
                _write_private(pw_file, (secrets.token_urlsafe(24) + "\n").encode())
            lines.append(f"{identity}:{pw_file.read_text().strip()}")
        _write_private(directory / "router-passwords.txt", ("\n".join(lines) + "\n").encode())
    acl = access_control(rights, Keys(robot_id).all(), auth)
    (directory / "acl.json5").write_text(acl_text(acl, source))
    manifest.write_text(
        json.dumps(
            {"version": 1, "auth": auth, "robot_id": robot_id, "identities": identities, "hosts": hosts}, indent=1
        )
        + "\n"
    )
    sec = SecurityDir.load(directory)
    default_listen = "tls/0.0.0.0:7447" if auth == "mtls" else "tcp/0.0.0.0:7447"
    (directory / "router.json5").write_text(router_config_text(sec, listen or default_listen, root))
    os.chmod(directory / "router.json5", 0o600)  # holds the router's passwords with usrpwd
    return sec


def check(directory: str | Path, raw: dict[str, Any], config=None) -> SecurityDir:
    """The security directory of a robot about to start, checked against its config: the
    same robot id, an identity for every service, and an ACL derived from the services as
    they are declared now (an outdated ACL would cut a service off without a word)."""
    sec = SecurityDir.load(directory)
    robot_id, rights = robot_rights(raw)
    if sec.robot_id != robot_id:
        raise ConfigError(f"security directory {directory} is for robot {sec.robot_id!r}, not {robot_id!r}")
    missing = [name for name in rights if name not in sec.identities]
    if missing:
        raise ConfigError(
            f"security directory {directory} has no identity for {', '.join(missing)}: "
            "run `minibus security init DIR --config ...` again"
        )
    if sec.auth == "mtls" and config is not None:
        hosts = json.loads((sec.path / MANIFEST).read_text()).get("hosts") or []
        for endpoint in config.bus.connect_endpoints():
            host = endpoint.split("/", 1)[1].split("#", 1)[0].split("?", 1)[0].rsplit(":", 1)[0].strip("[]")
            if host not in hosts:
                raise ConfigError(
                    f"the router's certificate in {directory} names {', '.join(hosts)}, not {host} "
                    f"(of {endpoint}): run `minibus security init DIR --host {host}` again"
                )
    if read_acl(sec.path / "acl.json5") != access_control(rights, Keys(robot_id).all(), sec.auth):
        raise ConfigError(
            f"{sec.path / 'acl.json5'} does not match the services of this config: "
            "run `minibus security init DIR --config ...` again"
        )
    return sec
