"""A secured `marlguard router`: TLS, user/password and the marlguard ACL, with real processes on loopback.

Certificates are made for the test with the ``openssl`` command (a CA and a router certificate for
localhost). The router is started from the shipped example file, its paths overridden by flags.
"""

from __future__ import annotations

import shutil
import subprocess
import time
from pathlib import Path

import pytest

from marlguard.streams.errors import ConfigError
from marlguard.streams.transport import keys
from marlguard.streams.transport.acl import marlguard_acl
from marlguard.streams.transport.session import SessionSettings, TlsSettings, open_session, session
from marlguard.streams.transport.subscribe import RecordSubscriber
from tests.conftest import REPO, free_port, marlguard, start_router, stop

EXAMPLE = REPO / "tools" / "examples" / "secure-router.json5"
USERS = {"generator": "gen-secret", "detector": "det-secret", "observer": "obs-secret"}
pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl command")


def make_certs(folder: Path) -> dict[str, str]:
    """A throw-away CA and a router certificate for localhost / 127.0.0.1 signed by it."""
    def ssl(*args):
        subprocess.run(["openssl", *args], cwd=folder, check=True, capture_output=True)

    ssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca.key", "-out", "ca.pem", "-days", "1",
        "-subj", "/CN=marlguard-test-ca")
    ssl("req", "-newkey", "rsa:2048", "-nodes", "-keyout", "key.pem", "-out", "r.csr", "-subj", "/CN=localhost")
    (folder / "ext.cnf").write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\nbasicConstraints=CA:FALSE\n"
                                    "extendedKeyUsage=serverAuth,clientAuth\n")
    ssl("x509", "-req", "-in", "r.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial", "-out", "cert.pem",
        "-days", "1", "-extfile", "ext.cnf")
    (folder / "users.txt").write_text("".join(f"{u}:{p}\n" for u, p in USERS.items()))
    return {name: str(folder / f) for name, f in (("ca", "ca.pem"), ("cert", "cert.pem"), ("key", "key.pem"),
                                                  ("users", "users.txt"))}


@pytest.fixture(scope="module")
def secure_router(tmp_path_factory):
    certs = make_certs(tmp_path_factory.mktemp("certs"))
    endpoint = f"tls/localhost:{free_port()}"
    proc = start_router(endpoint, "--config", str(EXAMPLE), "--tls-cert", certs["cert"], "--tls-key", certs["key"],
                        "--tls-ca", certs["ca"], "--users", certs["users"])
    yield endpoint, certs
    stop(proc)


def client(endpoint, certs, user=None, password=None, timeout_ms=2000) -> SessionSettings:
    return SessionSettings(connect=[endpoint], tls=TlsSettings(root_ca=certs["ca"]), user=user, password=password,
                           connect_timeout_ms=timeout_ms)


def test_the_example_file_holds_the_acl_the_flag_builds():
    text = EXAMPLE.read_text()
    body = "\n".join(line.split("//")[0] for line in text.splitlines())  # strip json5 comments
    acl = marlguard_acl(["generator"], ["detector"], ["observer"])
    for rule in acl["rules"]:
        assert f'id: "{rule["id"]}"' in body
        for key in rule["key_exprs"]:
            assert f'"{key}"' in body
    assert 'default_permission: "deny"' in body


@pytest.mark.parametrize("who", ["no credentials", "wrong password", "unknown user", "no TLS"])
def test_clients_that_do_not_belong_cannot_connect(secure_router, who):
    endpoint, certs = secure_router
    settings = {"no credentials": client(endpoint, certs),
                "wrong password": client(endpoint, certs, "generator", "guess"),
                "unknown user": client(endpoint, certs, "mallory", "gen-secret"),
                "no TLS": SessionSettings(connect=[endpoint.replace("tls/", "tcp/")], user="generator",
                                          password="gen-secret", connect_timeout_ms=2000)}[who]
    t0 = time.monotonic()
    with pytest.raises(ConfigError) as info:
        open_session(settings)
    message = str(info.value)
    assert time.monotonic() - t0 < 10 and "\n" not in message and "cannot open a Zenoh client session" in message
    assert "password" in message  # names the likely cause, since Zenoh says only "Timeout"


def test_the_cli_names_the_refusal_in_one_line(secure_router, tmp_path):
    endpoint, certs = secure_router
    pw = tmp_path / "pw"
    pw.write_text("wrong\n")
    res = subprocess.run(marlguard("synth", "--connect", endpoint, "--tls-ca", certs["ca"], "--user", "generator",
                                   "--password-file", str(pw), "--episodes", "1", "--wait", "0"),
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 1 and res.stderr.count("\n") == 1 and "error: cannot open" in res.stderr


def test_the_acl_lets_only_generators_feed_and_only_detectors_judge(secure_router):
    """Each user puts one payload on every kind; the observer sees exactly the allowed (user, kind) pairs."""
    endpoint, certs = secure_router
    got: list[tuple[str, bytes]] = []
    kinds = ("begin", "step", "end", "truth", "verdict")
    with session(client(endpoint, certs, "observer", USERS["observer"])) as obs:
        sub = obs.declare_subscriber(f"{keys.ROOT}/**", lambda s: got.append((str(s.key_expr), s.payload.to_bytes())))
        for user in ("generator", "detector", "observer"):
            with session(client(endpoint, certs, user, USERS[user])) as sess:
                for kind in kinds:
                    pub = sess.declare_publisher(keys.stream_key("spread", 0, "acl", kind))
                    pub.put(f"{user}:{kind}".encode())
                sess.put(keys.diag_key("detector", user), f"{user}:diag".encode())
                for _ in sess.liveliness().get(keys.ALIVE_ALL, timeout=2.0):  # the puts are at the router
                    pass
        time.sleep(0.5)
        sub.undeclare()
    seen = {payload.decode() for _, payload in got}
    allowed = {f"generator:{k}" for k in kinds[:4]} | {"detector:verdict"} | {f"{u}:diag" for u in USERS}
    assert seen == allowed


def test_an_authenticated_stream_goes_through_end_to_end(secure_router, tmp_path):
    """The generator and a subscriber, both authenticated, over TLS: every record arrives and decodes."""
    endpoint, certs = secure_router
    pw = tmp_path / "pw"
    pw.write_text(USERS["generator"])
    with session(client(endpoint, certs, "observer", USERS["observer"])) as obs, \
            RecordSubscriber(obs, [keys.env_keyexpr("spread")], "test", "sec") as sub:
        res = subprocess.run(marlguard("synth", "--connect", endpoint, "--tls-ca", certs["ca"], "--user", "generator",
                                       "--password-file", str(pw), "--episodes", "2", "--steps", "5", "--run", "sec"),
                             capture_output=True, text=True, timeout=60)
        assert res.returncode == 0, res.stderr
        n = 0
        while sub.get(timeout_s=3.0) is not None:
            n += 1
    assert n == 2 * (2 + 2 * 5) and not sub.rejects


def test_flags_alone_configure_tls_users_and_the_acl(tmp_path):
    """No file: --tls-cert/--tls-key/--users/--acl build the same policy (here: a detector cannot feed)."""
    certs = make_certs(tmp_path)
    endpoint = f"tls/localhost:{free_port()}"
    proc = start_router(endpoint, "--tls-cert", certs["cert"], "--tls-key", certs["key"], "--users", certs["users"],
                        "--acl", "generator=generator;detector=detector;reader=observer")
    try:
        got = []
        with session(client(endpoint, certs, "observer", USERS["observer"])) as obs:
            obs.declare_subscriber(f"{keys.ROOT}/**", lambda s: got.append(s.payload.to_bytes()))
            for user in ("detector", "generator"):
                with session(client(endpoint, certs, user, USERS[user])) as sess:
                    sess.put(keys.stream_key("spread", 0, "flags", "step"), user.encode())
                    for _ in sess.liveliness().get(keys.ALIVE_ALL, timeout=2.0):
                        pass
            time.sleep(0.5)
    finally:
        stop(proc)
    assert got == [b"generator"]


@pytest.mark.parametrize("roles", ["generator=", "admin=x", "generator=a;detector"])
def test_malformed_roles_are_named(roles):
    from marlguard.streams.transport.acl import parse_roles

    with pytest.raises(ConfigError, match="--acl"):
        parse_roles(roles)


def test_an_acl_needs_both_sides():
    with pytest.raises(ConfigError, match="generator and one detector"):
        marlguard_acl(["g"], [])
