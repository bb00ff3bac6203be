"""Child processes of marlguard commands: started with this interpreter, always reaped."""

from __future__ import annotations

import contextlib
import subprocess
import sys
import threading
import time

from marlguard.streams.errors import RuntimeFailure


def marlguard_cmd(*args: str) -> list[str]:
    """The argv that runs ``marlguard ARGS`` with this interpreter (no reliance on PATH)."""
    return [sys.executable, "-m", "marlguard.tools.cli", *args]


@contextlib.contextmanager
def child(*args: str, stop_timeout_s: float = 5.0, **popen):
    """Runs ``marlguard ARGS`` as a child process; terminates it (SIGTERM, then SIGKILL after
    ``stop_timeout_s``) if still running at exit."""
    proc = subprocess.Popen(marlguard_cmd(*args), **popen)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=stop_timeout_s)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def wait_for_token(session, keyexpr: str, proc: subprocess.Popen, what: str, timeout_s: float = 60.0) -> None:
    """Returns once a liveliness token matching ``keyexpr`` is alive (the child ``proc`` declares it when it
    is ready); RuntimeFailure if ``proc`` exits first or ``timeout_s`` passes."""
    import zenoh

    up = threading.Event()

    def seen(sample) -> None:  # on Zenoh's thread
        if sample.kind == zenoh.SampleKind.PUT:
            up.set()

    sub = session.liveliness().declare_subscriber(keyexpr, seen, history=True)
    try:
        deadline = time.monotonic() + timeout_s
        while not up.wait(0.1):
            if proc.poll() is not None:
                raise RuntimeFailure(f"{what} exited with code {proc.returncode} before it was ready")
            if time.monotonic() > deadline:
                raise RuntimeFailure(f"{what} was not ready after {timeout_s:g} s")
    finally:
        sub.undeclare()


class ChildWatch:
    """Says once, through ``say``, that a child process exited (and ``then``: what that means); checked at
    most once a second. ``proc`` None: nothing to watch."""

    def __init__(self, proc: subprocess.Popen | None, what: str, say, then: str = ""):
        self.proc, self.what, self.say, self.then = proc, what, say, then
        self._checked = 0.0
        self.exited = proc is None

    def check(self) -> None:
        now = time.monotonic()
        if self.exited or now - self._checked < 1.0:
            return
        self._checked = now
        if self.proc.poll() is not None:
            self.exited = True
            self.say(f"{self.what} exited with code {self.proc.returncode}" + (f": {self.then}" if self.then else ""))
