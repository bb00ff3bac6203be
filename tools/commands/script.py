"""The entry point of the maintainer scripts run with ``python -m`` (not subcommands of `marlguard`): what
tools/cli.py main does for a subcommand, for one parser: logging on stderr, every MarlguardError one line."""

from __future__ import annotations

import argparse
import logging
import os
import sys


def script_main(name: str, parser: argparse.ArgumentParser, run, argv: list[str] | None = None) -> int:
    os.environ.setdefault("OMP_NUM_THREADS", "1")  # as the command: one torch thread
    from marlguard.streams.errors import MarlguardError

    args = parser.parse_args(argv)
    logging.basicConfig(level="INFO", format=f"{name}: %(message)s", force=True)
    try:
        return int(run(args) or 0)
    except (MarlguardError, ValueError) as err:  # one line, as tools/cli.py prints them
        print(f"{name}: error: {err}", file=sys.stderr)
        return getattr(err, "exit_code", 2)
    except OSError as err:
        where = f"{err.filename}: " if err.filename else ""
        print(f"{name}: error: {where}{err.strerror or err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{name}: interrupted", file=sys.stderr)
        return 130
