"""The `marlguard` command: one dispatcher, one module per subcommand.

Every subcommand prints a one-line error and exits 2 on bad input (a missing file, a malformed dataset, a
router that does not answer) instead of a traceback; Ctrl-C and SIGTERM stop it cleanly, closing every
Zenoh session on the way out.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys

# One torch thread per process: small networks on a 2-core machine ran 12x slower with two threads beside
# another busy process. Set before torch is first imported (every torch import in the command is lazy).
os.environ.setdefault("OMP_NUM_THREADS", "1")

from marlguard.streams.errors import StreamsError

from . import (
    bench,
    bench_streams,
    calibrate_attacks,
    demo,
    detect_cmd,
    evaluate_cmd,
    fit_cmd,
    generate_cmd,
    inspect_cmd,
    recon_cmd,
    router_cmd,
    score_cmd,
    soak,
    sweep_cmd,
    synthetic,
    tap_cmd,
    train_adversary_cmd,
    train_cmd,
)

SUBCOMMANDS = (router_cmd, train_cmd, recon_cmd, train_adversary_cmd, generate_cmd, calibrate_attacks, sweep_cmd, tap_cmd, fit_cmd, score_cmd,
               evaluate_cmd, detect_cmd, inspect_cmd, synthetic, demo,
               bench, bench_streams, soak)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="marlguard",
        description="Streaming anomaly detection for cooperative multi-agent RL, and the attack generator "
        "it is tested against. Every subcommand works on the embedded default: a Zenoh router on "
        "tcp/127.0.0.1:7447 (`marlguard router`).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module in SUBCOMMANDS:
        module.add_parser(sub)
    return parser


def _terminate(signum, frame):
    # SIGTERM unwinds like Ctrl-C, so `finally` blocks close Zenoh sessions and remove temporary files.
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    signal.signal(signal.SIGTERM, _terminate)
    try:
        return int(args.func(args) or 0)
    except StreamsError as err:
        print(f"marlguard {args.command}: error: {err}", file=sys.stderr)
        return 2
    except OSError as err:  # a file that cannot be read or written: say which, no traceback
        where = f"{err.filename}: " if err.filename else ""
        print(f"marlguard {args.command}: error: {where}{err.strerror or err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"marlguard {args.command}: interrupted", file=sys.stderr)
        return 130


def add_zenoh_flags(p: argparse.ArgumentParser, connect: bool = True, listen: bool = False) -> None:
    """The common flags: where the router is (or where to listen) and an optional Zenoh json5 file."""
    from marlguard.streams.session import DEFAULT_ENDPOINT

    if connect:
        p.add_argument("--connect", metavar="EP", action="append", default=None,
                       help=f"Zenoh endpoint of the router (default {DEFAULT_ENDPOINT}; repeat for several)")
    if listen:
        p.add_argument("--listen", metavar="EP", action="append", default=None,
                       help=f"endpoint to listen on (default {DEFAULT_ENDPOINT}; repeat for several)")
    p.add_argument("--config", metavar="FILE", default=None,
                   help="a Zenoh json5 configuration file (TLS, user/password, ACL ...); flags override it")
    from .security_flags import add_security_flags

    add_security_flags(p, router=listen)


def client_settings(args):
    from marlguard.streams.session import DEFAULT_ENDPOINT, SessionSettings

    from .security_flags import apply_security

    settings = SessionSettings(mode="client", connect=args.connect or [DEFAULT_ENDPOINT], config_file=args.config)
    return apply_security(settings, args)


if __name__ == "__main__":
    sys.exit(main())
