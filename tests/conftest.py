"""Shared fixtures: a real `marlguard router` on a free loopback port, run as its own process."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

# One torch thread, as every marlguard command uses: in-process results then match the commands' and
# do not depend on how busy the machine is.
torch.set_num_threads(1)

REPO = Path(__file__).resolve().parents[1]

# A shell without job control starts a background command (`make test &`, a CI step run with `&`) with SIGINT
# ignored, and every child inherits that: then no router or detector a test stops with Ctrl-C would ever see it
# (each waits out stop()'s timeout and is killed). Give this process Python's own Ctrl-C handling back: children
# then start with SIGINT at its default, as they do from a terminal.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def marlguard(*args: str) -> list[str]:
    return [sys.executable, "-m", "marlguard.tools.cli", *args]


def start_router(endpoint: str, *extra: str) -> subprocess.Popen:
    """Starts `marlguard router` and waits for its 'listening' line."""
    proc = subprocess.Popen(marlguard("router", "--listen", endpoint, *extra), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    if "listening" not in line:
        proc.kill()
        raise RuntimeError(f"router did not start: {line!r} {proc.stderr.read()}")
    return proc


def stop(proc: subprocess.Popen, sig=signal.SIGINT, timeout: float = 10.0) -> int:
    """Stops a process the way a user would (Ctrl-C), killing it only if it does not exit."""
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            raise AssertionError(f"{proc.args} did not exit within {timeout} s of {sig!r}") from None
    return proc.returncode


@pytest.fixture
def router():
    """The endpoint of a fresh router process, stopped with Ctrl-C after the test."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = start_router(endpoint)
    time.sleep(0.1)
    yield endpoint
    stop(proc)


@pytest.fixture(autouse=True)
def _one_thread(monkeypatch):
    monkeypatch.setenv("OMP_NUM_THREADS", os.environ.get("OMP_NUM_THREADS", "1"))
