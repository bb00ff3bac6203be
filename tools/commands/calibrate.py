"""Builds the closed-loop calibration tables of the thresholded attacks (timed, counterfactual, stealthy), one
JSON per env x attack x setting x compromised agent, and their manifest, into --out (default
out/calibrations; `make refresh-shipped` rebuilds the shipped ones, generator/attacks/calibrations/<mode>/ for each
execution mode).

    python -m marlguard.tools.commands.calibrate [--env spread deception] [--attack timed counterfactual stealthy]
                                                [--setting white] [--episodes 5000]
    marlguard calibrate ...                      (the same, as a subcommand)

Each table is computed on the ``attack_calibration`` seed range (generator/attacks/calibrate_loop.py) for the
shipped team of its environment, or --team; black-box tables use the attacker's learned models (--blackbox, default the
shipped ones of --execution).
"""

from __future__ import annotations

import argparse
import sys

from marlguard.generator.attacks import ATTACKS

THRESHOLDED = tuple(name for name, cls in ATTACKS.items() if cls.needs_threshold_table)


def add_parser(sub) -> None:
    p = sub.add_parser("calibrate", help="closed-loop rate -> threshold tables of the thresholded attacks",
                       description=__doc__)
    _arguments(p)
    p.set_defaults(func=run)


def _arguments(p: argparse.ArgumentParser) -> None:
    from marlguard.tools.commands.execution_flag import add_execution_flag

    p.add_argument("--env", nargs="+", default=["spread", "deception"], choices=["spread", "deception"])
    p.add_argument("--attack", nargs="+", default=list(THRESHOLDED), choices=THRESHOLDED)
    p.add_argument("--setting", nargs="+", default=["white"], choices=["white", "black"])
    p.add_argument("--compromised", type=int, default=None, metavar="AGENT",
                   help="compromised agent (default: the paper's, 0 in spread, the first good agent in deception)")
    p.add_argument("--team", metavar="PATH", help="team directory (default: the shipped team of each env)")
    p.add_argument("--blackbox", metavar="DIR", default=None,
                   help="black-box models (marlguard recon) for --setting black (default: the shipped ones)")
    p.add_argument("--episodes", type=int, default=5000, help="episodes per closed-loop run (default 5000)")
    p.add_argument("--out", metavar="DIR", default="out/calibrations",
                   help="table folder (default out/calibrations under the working directory; the shipped tables, "
                        "generator/attacks/calibrations/<mode>/, change only when named here: `make refresh-shipped`)")
    add_execution_flag(p)
    p.add_argument("--quiet", action="store_true")


def run(args) -> int:
    from marlguard.tools.lab.calibration import CalibrationJob, calibrate_tables

    job = CalibrationJob(attacks=tuple(args.attack), out=args.out, envs=tuple(args.env), settings=tuple(args.setting),
                         compromised=args.compromised, team=args.team, blackbox=args.blackbox, episodes=args.episodes,
                         execution=args.execution)
    calibrate_tables(job, **({"log": lambda s: None} if args.quiet else {}))
    return 0


def main(argv=None) -> int:
    """``python -m marlguard.tools.commands.calibrate ...`` = ``marlguard calibrate ...``."""
    from marlguard.tools.cli import main as cli_main

    return cli_main(["calibrate", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())
