"""Child processes of marlguard commands: started with this interpreter, always reaped."""

from __future__ import annotations

import contextlib
import subprocess
import sys


def marlguard_cmd(*args: str) -> list[str]:
    """The argv that runs ``marlguard ARGS`` with this interpreter (no reliance on PATH)."""
    return [sys.executable, "-m", "marlguard.tools.cli", *args]


@contextlib.contextmanager
def child(*args: str, **popen):
    """Runs ``marlguard ARGS`` as a child process; terminates it (then kills it) if still running at exit."""
    proc = subprocess.Popen(marlguard_cmd(*args), **popen)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
