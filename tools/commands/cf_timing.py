"""When the black-box counterfactual fires against the white-box one, in deception under sampled execution (a
maintainer script, not a subcommand; generator/blackbox/timing_check.py measures it), as JSON on stdout:

    python -m marlguard.tools.commands.cf_timing [--episodes 200] [--rates 0.25,0.5] [--damage-episodes 400]

the per-step ranking of each black-box rule against the white-box score, and the damage each does at the
given rates with a threshold calibrated in closed loop for it (--rates "": no damage rows).
"""

from __future__ import annotations

import argparse
import json
import sys


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m marlguard.tools.commands.cf_timing", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=200, help="clean episodes of the ranking comparison")
    p.add_argument("--rates", default="0.25,0.5", help="comma-separated rates of the damage rows")
    p.add_argument("--damage-episodes", type=int, default=400, help="held-out episodes per damage row")
    return p


def run(args) -> int:
    import torch

    from marlguard.generator.blackbox import load_for_team
    from marlguard.generator.blackbox.timing_check import damage, ranking, step_scores
    from marlguard.generator.maddpg.team import load_shipped

    torch.set_num_threads(1)
    try:
        rates = [float(r) for r in args.rates.split(",") if r.strip()]
    except ValueError:
        raise ValueError(f"--rates: {args.rates!r} is not a comma-separated list of numbers") from None
    team = load_shipped("deception")
    models = load_for_team(team, None, execution="sampled")
    report = {"episodes": args.episodes, "ranking": ranking(step_scores(team, models, args.episodes)),
              "damage": {f"{r:g}": damage(team, models, r, args.damage_episodes) for r in rates}}
    print(json.dumps(report, indent=1))
    return 0


def main(argv: list[str] | None = None) -> int:
    from marlguard.tools.commands.script import script_main

    return script_main("cf_timing", build_parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
