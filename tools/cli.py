"""The `marlguard` command: one dispatcher, one module per subcommand.

Exit codes: 0 success, 1 runtime failure (a router that does not answer, a child that died), 2 user error
(a bad flag, a missing file, a malformed dataset or model), 130 Ctrl-C. Every error is one line,
``marlguard <command>: error: <what and where>``, printed here and nowhere else, never a traceback. Ctrl-C and
SIGTERM stop a command cleanly, closing every Zenoh session on the way out.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys

# One torch thread per process: small networks on a 2-core machine ran 12x slower with two threads beside
# another busy process. Set before torch is first imported (every torch import in the command is lazy).
os.environ.setdefault("OMP_NUM_THREADS", "1")

from marlguard.tools.commands import (
    bench,
    bench_publish,
    calibrate,
    demo,
    detect,
    evaluate,
    export_policy,
    fit,
    generate,
    inspect,
    recon,
    record,
    reproduce,
    router,
    score,
    score_lane,
    soak,
    sweep,
    synth,
    tap,
    train,
    train_adversary,
)
from marlguard.tools.commands.script import reporting_errors

SERVICES = ("router", "detect", "record", "score-lane", "tap", "soak")  # their status lines carry timestamps
SUBCOMMANDS = (router, train, recon, train_adversary, export_policy, generate, calibrate, sweep, tap, fit, score,
               evaluate, detect, record, score_lane, inspect, synth, demo, bench, bench_publish, soak, reproduce)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="marlguard",
        description="Streaming anomaly detection for cooperative multi-agent RL, and the attack generator "
        "it is tested against. Every subcommand works on the embedded default: a Zenoh router on "
        "tcp/127.0.0.1:7447 (`marlguard router`).",
    )
    parser.add_argument("--version", action="version", version=f"marlguard {_version()}")
    parser.add_argument("--log-level", default="INFO", type=str.upper,
                        choices=["DEBUG", "INFO", "WARNING", "ERROR"],
                        help="how much the libraries say on stderr (default INFO)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module in SUBCOMMANDS:
        module.add_parser(sub)
    return parser


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("marlguard")
    except PackageNotFoundError:  # running from a source tree that was never installed
        return "unknown (not installed)"


def _terminate(signum, frame):
    # SIGTERM unwinds like Ctrl-C, so `finally` blocks close Zenoh sessions and remove temporary files.
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    stamp = "%(asctime)s " if args.command in SERVICES else ""  # long-running services: when it was said
    logging.basicConfig(level=args.log_level, format=f"{stamp}marlguard {args.command}: %(message)s",
                        datefmt="%Y-%m-%dT%H:%M:%S", force=True)
    signal.signal(signal.SIGTERM, _terminate)
    # A shell's background job (`marlguard detect &` in a script) starts with SIGINT ignored, and Python then
    # keeps it ignored: Ctrl-C (or kill -INT) must stop a marlguard service however it was started.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    return reporting_errors(f"marlguard {args.command}", lambda: args.func(args))


if __name__ == "__main__":
    sys.exit(main())
