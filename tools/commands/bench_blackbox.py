"""The black-box models' report (a maintainer script, not a subcommand): speed, counterfactual ranking and
the damage of black- vs white-box randomly-timed attacks, as JSON on stdout:

    python -m marlguard.tools.commands.bench_blackbox [--episodes 1000] [--rates 0.25,0.5,1.0]

(tools/lab/bench/blackbox.py measures it).
"""

from __future__ import annotations

import argparse
import json
import sys


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m marlguard.tools.commands.bench_blackbox", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=1000, help="episodes per damage cell (0: no damage rows)")
    p.add_argument("--rates", default="0.25,0.5,1.0", help="comma-separated attack rates of the damage rows")
    return p


def run(args) -> int:
    import torch

    from marlguard.tools.lab.bench.blackbox import blackbox_report

    torch.set_num_threads(1)
    try:
        rates = tuple(float(r) for r in args.rates.split(","))
    except ValueError:
        raise ValueError(f"--rates: {args.rates!r} is not a comma-separated list of numbers") from None
    print(json.dumps(blackbox_report(args.episodes, rates), indent=1))
    return 0


def main(argv: list[str] | None = None) -> int:
    from marlguard.tools.commands.script import script_main

    return script_main("bench_blackbox", build_parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
