"""``minibus security init DIR``: certificates (or passwords) and the router's access control.

See :mod:`minibus.run.security` for what the directory holds and what each identity may do.
"""

from __future__ import annotations

import sys
from pathlib import Path

from minibus.cli.common import load
from minibus.config.paths import REPO_ROOT
from minibus.config.runtime import default_config_path


def register(sub) -> None:
    p = sub.add_parser(
        "security",
        help="make the identities and access control of a secured robot",
        description=__doc__.splitlines()[0],
    )
    verbs = p.add_subparsers(dest="verb", metavar="VERB", required=True)
    init = verbs.add_parser(
        "init",
        help="create (or complete) a security directory for a robot config",
        description="A CA and one certificate per service (common name = service), "
        "plus router, supervisor and operator; acl.json5 derived from the "
        "services' declared topics; router.json5 for zenohd.",
    )
    init.add_argument("directory", metavar="DIR")
    init.add_argument("--config", type=Path, default=None, help="robot config (default: config/robot.yaml)")
    init.add_argument(
        "--auth",
        choices=["mtls", "usrpwd"],
        default="mtls",
        help="mtls: mutual TLS, certificates (default); usrpwd: user/password, no encryption",
    )
    init.add_argument(
        "--host",
        action="append",
        default=None,
        metavar="NAME",
        help="a name or address services connect to the router by (repeatable; default: localhost and 127.0.0.1)",
    )
    init.add_argument(
        "--listen",
        default=None,
        metavar="ENDPOINT",
        help="router.json5's listen endpoint (default tls/0.0.0.0:7447, tcp/ with usrpwd)",
    )
    init.add_argument(
        "--router-root",
        default=None,
        metavar="PATH",
        help="where the router (zenohd) sees DIR, for the paths of router.json5 "
        "(e.g. /zenoh/security in docker/compose.yaml; default: DIR)",
    )
    init.set_defaults(func=run)


def run(args) -> int:
    from minibus.run.security import init

    args.connect = args.robot = None
    _config, raw, _vocab = load(args)
    source = Path(args.config or default_config_path()).resolve()
    try:  # the config's path as a reader of the repository sees it, not this machine's
        source = source.relative_to(REPO_ROOT)
    except ValueError:
        source = Path(source.name)
    sec = init(
        args.directory, raw, source=source, auth=args.auth, hosts=args.host, listen=args.listen, root=args.router_root
    )
    what = "certificates" if sec.auth == "mtls" else "passwords"
    print(
        f"minibus: {sec.path}: {what} for {len(sec.identities)} identities "
        f"({', '.join(sec.identities)}), acl.json5 and router.json5 for robot {sec.robot_id!r}",
        file=sys.stderr,
    )
    print(
        f"minibus: start the robot with `minibus up --security {args.directory}`; "
        f"tools take --security {args.directory}",
        file=sys.stderr,
    )
    return 0
