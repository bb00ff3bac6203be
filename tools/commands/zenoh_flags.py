"""Security flags shared by every subcommand that opens a Zenoh session (TLS, user/password, ACL).

They override what a ``--config`` file says. A password never goes on the command line (``ps`` shows it):
it comes from ``--password-file`` or the ``MARLGUARD_PASSWORD`` environment variable.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from marlguard.streams.errors import ConfigError
from marlguard.streams.transport.session import SessionSettings, TlsSettings

PASSWORD_ENV = "MARLGUARD_PASSWORD"


def add_security_flags(p: argparse.ArgumentParser, router: bool) -> None:
    g = p.add_argument_group("security (override --config)")
    g.add_argument("--tls-ca", metavar="PEM", help="CA certificate that signed the router's (or, with --mtls, "
                   "the clients') certificate; use tls/HOST:PORT endpoints")
    if router:
        g.add_argument("--tls-cert", metavar="PEM", help="the router's certificate (its name must match HOST)")
        g.add_argument("--tls-key", metavar="PEM", help="the router's private key")
        g.add_argument("--mtls", action="store_true", help="also require client certificates signed by --tls-ca")
        g.add_argument("--users", metavar="FILE", help="user:password lines; clients must authenticate as one")
        g.add_argument("--acl", metavar="ROLES", help="the marlguard access-control list for these users, e.g. "
                       "'generator=gen;detector=det1,det2;reader=ops': only generators put begin/step/end/truth, "
                       "only detectors put verdicts, everyone listed may subscribe (streams/transport/acl.py)")
    else:
        g.add_argument("--tls-cert", metavar="PEM", help="this client's certificate (routers with --mtls)")
        g.add_argument("--tls-key", metavar="PEM", help="this client's private key (routers with --mtls)")
        g.add_argument("--user", metavar="NAME", help="user name for the router's user/password check")
        g.add_argument("--password-file", metavar="FILE",
                       help=f"file holding the password (default: the {PASSWORD_ENV} environment variable)")


def apply_security(s: SessionSettings, args) -> SessionSettings:
    """Fills ``s`` with what the security flags ask for; ConfigError naming a missing file."""
    ca, cert, key = (getattr(args, n, None) for n in ("tls_ca", "tls_cert", "tls_key"))
    for flag, path in (("--tls-ca", ca), ("--tls-cert", cert), ("--tls-key", key),
                       ("--users", getattr(args, "users", None)), ("--password-file", getattr(args, "password_file", None))):
        if path and not Path(path).is_file():
            raise ConfigError(f"{path}: file of {flag} not found")
    if ca or cert or key:
        s.tls = TlsSettings(root_ca=ca, certificate=cert, private_key=key, mtls=bool(getattr(args, "mtls", False)))
    if getattr(args, "users", None):
        s.credentials_file = args.users
    if getattr(args, "acl", None):
        from marlguard.streams.transport.acl import marlguard_acl, parse_roles

        roles = parse_roles(args.acl)
        s.acl = marlguard_acl(roles["generator"], roles["detector"], roles["reader"])
    if getattr(args, "user", None):
        s.user, s.password = args.user, _password(args)
    return s


def _password(args) -> str:
    if args.password_file:
        return Path(args.password_file).read_text().strip()
    if PASSWORD_ENV in os.environ:
        return os.environ[PASSWORD_ENV]
    raise ConfigError(f"--user {args.user} needs --password-file or the {PASSWORD_ENV} environment variable")


def add_zenoh_flags(p: argparse.ArgumentParser, connect: bool = True, listen: bool = False) -> None:
    """The common flags: where the router is (or where to listen) and an optional Zenoh json5 file."""
    from marlguard.streams.transport.session import DEFAULT_ENDPOINT

    if connect:
        p.add_argument("--connect", metavar="EP", action="append", default=None,
                       help=f"Zenoh endpoint of the router (default {DEFAULT_ENDPOINT}; repeat for several)")
    if listen:
        p.add_argument("--listen", metavar="EP", action="append", default=None,
                       help=f"endpoint to listen on (default {DEFAULT_ENDPOINT}; repeat for several)")
    p.add_argument("--config", metavar="FILE", default=None,
                   help="a Zenoh json5 configuration file (TLS, user/password, ACL ...); flags override it")
    add_security_flags(p, router=listen)


def client_settings(args):
    from marlguard.streams.transport.session import DEFAULT_ENDPOINT, SessionSettings

    settings = SessionSettings(mode="client", connect=args.connect or [DEFAULT_ENDPOINT], config_file=args.config)
    return apply_security(settings, args)


def client_flags(args) -> list[str]:
    """The client flags of ``args`` as a command line, for a child that must join Zenoh the same way (the
    password travels as the file or the environment variable it came from, never on the command line)."""
    out: list[str] = []
    for endpoint in args.connect or []:
        out += ["--connect", endpoint]
    for flag, name in (("--config", "config"), ("--tls-ca", "tls_ca"), ("--tls-cert", "tls_cert"),
                       ("--tls-key", "tls_key"), ("--user", "user"), ("--password-file", "password_file")):
        if getattr(args, name, None):
            out += [flag, str(getattr(args, name))]
    return out
