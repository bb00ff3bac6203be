"""Command-line behaviour: one-line errors and clean exits."""

from __future__ import annotations

import os
import subprocess
import sys

from tests.conftest import free_port, marlguard, start_router, stop


def one_line_failure(*args: str, code: int = 2, env: dict | None = None) -> str:
    """Runs the command; it must fail with ``code`` (2 user error, 1 runtime failure) and one line."""
    res = subprocess.run(marlguard(*args), capture_output=True, text=True, timeout=60,
                         env={**os.environ, **(env or {})})
    assert res.returncode == code, res.stderr
    assert res.stderr.count("\n") == 1 and "Traceback" not in res.stderr, res.stderr
    return res.stderr


def test_router_on_a_busy_port_says_so():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = start_router(endpoint)
    try:
        msg = one_line_failure("router", "--listen", endpoint, code=1)
        assert "cannot open a Zenoh router session on " + endpoint in msg
    finally:
        assert stop(router) == 0


def test_router_with_a_malformed_endpoint():
    msg = one_line_failure("router", "--listen", "nonsense")
    assert "listen/endpoints" in msg and "must be of the form" in msg and "Json5Err" not in msg


def test_router_with_a_missing_config_file(tmp_path):
    assert "not found" in one_line_failure("router", "--config", str(tmp_path / "zenoh.json5"))


def test_tap_to_an_unwritable_place(router, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    msg = one_line_failure("tap", "--connect", router, "--out", str(blocker / "sub" / "x.parquet"), "--idle", "1")
    assert str(blocker) in msg and "cannot write a dataset there" in msg


def test_fit_help_names_every_registered_model():
    from marlguard.detector import REGISTRY

    res = subprocess.run(marlguard("fit", "--help"), capture_output=True, text=True, timeout=60)
    assert res.returncode == 0 and all(name in " ".join(res.stdout.split()) for name in REGISTRY), res.stdout


def test_version():
    res = subprocess.run(marlguard("--version"), capture_output=True, text=True, timeout=60)
    assert res.returncode == 0 and res.stdout.startswith("marlguard ") and res.stdout.split()[1][0].isdigit()


def test_an_unreachable_router_is_a_runtime_failure_and_rust_log_explains_it():
    closed = f"tcp/127.0.0.1:{free_port()}"
    msg = one_line_failure("synth", "--connect", closed, "--episodes", "1", code=1, env={"RUST_LOG": ""})
    assert "cannot open a Zenoh client session on " + closed in msg
    res = subprocess.run(marlguard("synth", "--connect", closed, "--episodes", "1"), capture_output=True,
                         text=True, timeout=60, env={**os.environ, "RUST_LOG": "zenoh=debug"})
    assert res.returncode == 1
    # zenoh's tracing log goes to stdout (its choice); marlguard's one-line error to stderr
    assert sum("zenoh" in line for line in res.stdout.splitlines()) >= 1, res.stdout + res.stderr


def test_zenoh_config_from_the_environment_is_the_base(tmp_path):
    missing = tmp_path / "nowhere.json5"
    msg = one_line_failure("synth", "--episodes", "1", env={"ZENOH_CONFIG": str(missing)})
    assert f"{missing}: Zenoh configuration file not found" in msg


def test_help_imports_neither_torch_nor_scikit_learn():
    """Every subcommand's parser is built for `marlguard --help` (and each `<command> --help`)."""
    code = ("import sys; from marlguard.tools.cli import build_parser; build_parser().format_help(); "
            "print(sorted(m for m in ('torch', 'sklearn', 'river', 'skops') if m in sys.modules))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0 and res.stdout.strip() == "[]", res.stdout + res.stderr


def test_ctrl_c_stops_a_service_started_with_sigint_ignored():
    """A shell script's background job starts with SIGINT ignored, and Python keeps it so unless told:
    the CLI must still stop on Ctrl-C (kill -INT), as the stop tests and operators' scripts expect."""
    import signal

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = subprocess.Popen(marlguard("router", "--listen", endpoint), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    assert "listening" in proc.stdout.readline()
    assert stop(proc) in (0, 130)  # stopped: 0 from its wait loop, 130 if the signal came before it
