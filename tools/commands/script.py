"""How a command ends: every MarlguardError as one line with its exit code, OSError naming the file, 130 on
Ctrl-C (:func:`reporting_errors`, used by tools/cli.py for every subcommand), and the entry of the maintainer
scripts run with ``python -m`` (:func:`script_main`: not subcommands of `marlguard`)."""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Callable


def reporting_errors(name: str, call: Callable[[], int | None], value_errors: bool = False) -> int:
    """``call()``'s exit code; an error it raises on purpose becomes one line ``<name>: error: ...`` on stderr
    and that error's exit code (2 user error, 1 runtime failure); 130 on Ctrl-C. ``value_errors``: a plain
    ValueError counts as a user error too (the maintainer scripts' libraries raise them)."""
    from marlguard.streams.errors import MarlguardError

    try:
        return int(call() or 0)
    except MarlguardError as err:  # the one place errors are printed
        print(f"{name}: error: {err}", file=sys.stderr)
        return err.exit_code
    except ValueError as err:
        if not value_errors:
            raise
        print(f"{name}: error: {err}", file=sys.stderr)
        return 2
    except OSError as err:  # a file that cannot be read or written: say which, no traceback
        where = f"{err.filename}: " if err.filename else ""
        print(f"{name}: error: {where}{err.strerror or err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{name}: interrupted", file=sys.stderr)
        return 130


def script_main(name: str, parser: argparse.ArgumentParser, run, argv: list[str] | None = None) -> int:
    """What tools/cli.py main does for a subcommand, for one parser: logging on stderr, one-line errors."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")  # as the command: one torch thread
    args = parser.parse_args(argv)
    logging.basicConfig(level="INFO", format=f"{name}: %(message)s", force=True)
    return reporting_errors(name, lambda: run(args), value_errors=True)
