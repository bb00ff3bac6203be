"""Zenoh session configuration from one place.

Every marlguard process opens its session through :func:`open_session`, so mode, endpoints, scouting and
security settings mean the same everywhere. Multicast scouting is off by default: sessions find each other
through the endpoints they are given, never by surprise on a shared network. TLS, user/password and the
access-control list are passed through as Zenoh configuration (see zenoh's DEFAULT_CONFIG.json5).

Precedence, lowest first: the file named by the ``ZENOH_CONFIG`` environment variable (zenoh's own convention),
replaced by ``--config FILE`` when one is given; then the fields of :class:`SessionSettings` (``--connect``,
``--listen`` and the security flags). Zenoh's own log (Rust) follows ``RUST_LOG`` (default: errors only), e.g.
``RUST_LOG=zenoh=debug`` shows why a connection was refused (zenoh writes it to stdout); ``--log-level`` sets marlguard's Python logging
only.
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from marlguard.streams.errors import ConfigError, ConnectError

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
MODES = ("router", "peer", "client")


@dataclass
class TlsSettings:
    """Paths of PEM files; ``mtls`` also makes the router check client certificates."""

    root_ca: str | None = None  # CA that signed the other side's certificate
    certificate: str | None = None  # this side's certificate (listen and connect)
    private_key: str | None = None
    mtls: bool = False


@dataclass
class SessionSettings:
    """How a marlguard process joins Zenoh. Defaults: a client of the embedded router on loopback."""

    mode: str = "client"
    connect: list[str] = field(default_factory=lambda: [DEFAULT_ENDPOINT])
    listen: list[str] = field(default_factory=list)
    multicast_scouting: bool = False
    config_file: str | None = None  # a Zenoh json5 file applied first; the fields below override it
    tls: TlsSettings | None = None
    user: str | None = None
    password: str | None = None
    credentials_file: str | None = None  # router side: "user:password" lines (zenoh's dictionary_file)
    acl: dict | None = None  # zenoh's `access_control` object, passed through as is
    connect_timeout_ms: int = 5000
    extra: dict[str, object] = field(default_factory=dict)  # any other zenoh key -> value

    def __post_init__(self):
        if self.mode not in MODES:
            raise ConfigError(f"session mode {self.mode!r} is not one of {', '.join(MODES)}")


def router_settings(listen: str = DEFAULT_ENDPOINT, **kw) -> SessionSettings:
    """Settings of the in-process router: listens on ``listen``, connects nowhere."""
    return SessionSettings(mode="router", connect=[], listen=[listen], **kw)


def base_config_file(s: SessionSettings) -> str | None:
    """The json5 file the settings start from: ``config_file``, else ``$ZENOH_CONFIG``, else none."""
    return s.config_file or os.environ.get("ZENOH_CONFIG") or None


def build_config(s: SessionSettings) -> zenoh.Config:
    """The zenoh.Config these settings describe; ConfigError naming the key that Zenoh refused."""
    base = base_config_file(s)
    if base:
        path = Path(base)
        if not path.is_file():
            raise ConfigError(f"{path}: Zenoh configuration file not found")
        try:
            cfg = zenoh.Config.from_file(str(path))
        except Exception as err:  # zenoh raises ZError with a Rust location; keep its first line
            raise ConfigError(f"{path}: not a valid Zenoh configuration ({_first_line(err)})") from None
    else:
        cfg = zenoh.Config()
    for key, value in _entries(s):
        try:
            cfg.insert_json5(key, json.dumps(value))
        except Exception as err:
            raise ConfigError(f"Zenoh configuration key {key!r} refused: {_first_line(err)}") from None
    return cfg


def _entries(s: SessionSettings):
    """(key, value) pairs of the Zenoh configuration, in the order they are inserted."""
    yield "mode", s.mode
    has_file = base_config_file(s) is not None
    if s.connect or not has_file:
        yield "connect/endpoints", list(s.connect)
    if s.listen or not has_file:
        yield "listen/endpoints", list(s.listen)
    yield "scouting/multicast/enabled", s.multicast_scouting
    if s.mode == "client":
        yield "connect/timeout_ms", s.connect_timeout_ms
    if s.tls:
        yield from _tls_entries(s.tls)
    yield from _auth_entries(s)
    yield from s.extra.items()


def _tls_entries(tls: TlsSettings):
    base = "transport/link/tls"
    if tls.root_ca:
        yield f"{base}/root_ca_certificate", tls.root_ca
    if tls.certificate:
        yield f"{base}/listen_certificate", tls.certificate
        yield f"{base}/connect_certificate", tls.certificate
    if tls.private_key:
        yield f"{base}/listen_private_key", tls.private_key
        yield f"{base}/connect_private_key", tls.private_key
    yield f"{base}/enable_mtls", tls.mtls


def _auth_entries(s: SessionSettings):
    if s.user is not None:
        yield "transport/auth/usrpwd/user", s.user
        yield "transport/auth/usrpwd/password", s.password or ""
    if s.credentials_file:
        yield "transport/auth/usrpwd/dictionary_file", s.credentials_file
    if s.acl is not None:
        yield "access_control", s.acl


def open_session(s: SessionSettings) -> zenoh.Session:
    """Opens a Zenoh session; ConnectError (exit 1) with a one-line reason when it cannot."""
    init_zenoh_log()
    cfg = build_config(s)
    try:
        return zenoh.open(cfg)
    except Exception as err:
        where = ", ".join(s.listen if s.mode == "router" else s.connect) or "(configuration file)"
        hint = "" if s.mode == "router" else _client_hint(s)
        raise ConnectError(f"cannot open a Zenoh {s.mode} session on {where}: {_first_line(err)}{hint}") from None


@functools.cache
def init_zenoh_log() -> None:
    """Zenoh's Rust log, from ``RUST_LOG`` (errors only by default); zenoh ignores RUST_LOG until asked."""
    zenoh.init_log_from_env_or("error")


@contextlib.contextmanager
def session(s: SessionSettings):
    """A session closed on every exit path (zenoh's callback threads keep a process alive otherwise)."""
    sess = open_session(s)
    try:
        yield sess
    finally:
        with contextlib.suppress(Exception):
            sess.close()


def _client_hint(s: SessionSettings) -> str:
    """Zenoh reports a refused TLS handshake or password as a plain timeout: name the likely causes."""
    causes = ["is `marlguard router` running there?"]
    if any(ep.startswith("tls/") for ep in s.connect) or s.tls:
        causes.append("does --tls-ca sign the router's certificate for that host name?")
    causes.append("a router with --users refuses clients without the right --user and password"
                  if s.user is None else f"is the password of user {s.user!r} right and the user known there?")
    return f" ({'; '.join(causes)}; RUST_LOG=zenoh=debug shows why)"


def _first_line(err: Exception) -> str:
    """Zenoh's message without its Rust decorations (source locations, Debug wrappers)."""
    text = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
    cut = text.find(" at /")  # zenoh appends " at /path/to/file.rs:NN."
    text = text[:cut] if cut > 0 else text
    for wrapper in ("ZError('", 'Json5Err(Message { msg: "', "Json5Err(Message { msg: '"):
        text = text.removeprefix(wrapper)
    return text.strip().rstrip(".!'\"").strip()
