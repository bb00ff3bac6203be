"""Session configuration from one place; failures are one line, never a Rust traceback."""

from __future__ import annotations

import json

import pytest

from marlguard.streams.errors import ConfigError
from marlguard.streams.transport.session import (
    SessionSettings,
    TlsSettings,
    build_config,
    open_session,
    router_settings,
)
from tests.conftest import free_port


def test_defaults_are_a_loopback_client_without_multicast():
    cfg = json.loads(str(build_config(SessionSettings())))
    assert cfg["mode"] == "client"
    assert cfg["connect"]["endpoints"] == ["tcp/127.0.0.1:7447"]
    assert cfg["scouting"]["multicast"]["enabled"] is False


def test_security_settings_are_passed_through():
    s = router_settings("tls/127.0.0.1:7448", tls=TlsSettings("ca.pem", "cert.pem", "key.pem", mtls=True),
                        credentials_file="users.txt",
                        acl={"enabled": True, "default_permission": "deny", "rules": [], "subjects": [], "policies": []})
    cfg = json.loads(str(build_config(s)))
    tls = cfg["transport"]["link"]["tls"]
    assert tls["root_ca_certificate"] == "ca.pem" and tls["listen_certificate"] == "cert.pem" and tls["enable_mtls"]
    assert cfg["transport"]["auth"]["usrpwd"]["dictionary_file"] == "users.txt"
    assert cfg["access_control"]["default_permission"] == "deny"


def test_config_file_then_overrides(tmp_path):
    path = tmp_path / "z.json5"
    path.write_text('{ mode: "peer", listen: { endpoints: ["tcp/127.0.0.1:7999"] } }')
    cfg = json.loads(str(build_config(SessionSettings(mode="peer", connect=[], config_file=str(path)))))
    assert cfg["listen"]["endpoints"] == ["tcp/127.0.0.1:7999"]


@pytest.mark.parametrize("settings, message", [
    (lambda p: SessionSettings(config_file=str(p / "missing.json5")), "not found"),
    (lambda p: SessionSettings(extra={"no/such/key": 1}), "refused"),
    (lambda p: SessionSettings(connect=[f"tcp/127.0.0.1:{free_port()}"]), "cannot open a Zenoh client session"),
])
def test_failures_are_one_line(tmp_path, settings, message):
    with pytest.raises(ConfigError) as info:
        open_session(settings(tmp_path))
    assert message in str(info.value) and "\n" not in str(info.value) and ".rs:" not in str(info.value)


def test_bad_json5_file(tmp_path):
    path = tmp_path / "bad.json5"
    path.write_text("{ this is not json5")
    with pytest.raises(ConfigError, match="not a valid Zenoh configuration"):
        build_config(SessionSettings(config_file=str(path)))


def test_unknown_mode():
    with pytest.raises(ConfigError, match="mode"):
        SessionSettings(mode="broker")
