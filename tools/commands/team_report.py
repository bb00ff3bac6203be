"""Teams' clean figures with 95 % confidence intervals and their policies' entropy (tools/lab/team_report.py):

    python -m marlguard.tools.commands.team_report [TEAM_DIR ...] [--env spread deception] [--episodes 1000]
                                                  [--executions sampled soft] [--json FILE]

Each team (a directory with team.pt and manifest.json; default: the shipped teams of --env) runs episodes
0 .. n-1 of the team_evaluation seed range under each execution mode; prints one markdown table per env.
"""

from __future__ import annotations

import argparse
import sys


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m marlguard.tools.commands.team_report", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("teams", nargs="*", metavar="TEAM_DIR", help="team directories (default: the shipped teams)")
    p.add_argument("--env", nargs="+", choices=("spread", "deception"), default=["spread", "deception"],
                   help="the shipped teams reported when no TEAM_DIR is given")
    p.add_argument("--episodes", type=int, default=1000, help="team_evaluation episodes (default 1000)")
    p.add_argument("--executions", nargs="+", choices=("sampled", "soft"), default=["sampled", "soft"],
                   help="execution modes (default: both)")
    p.add_argument("--json", metavar="FILE", help="also write the reports as JSON here")
    return p


def run(args) -> int:
    import torch

    from marlguard.generator.maddpg.team import load_shipped, load_team
    from marlguard.streams.errors import UsageError
    from marlguard.tools.lab.team_report import markdown, team_report

    torch.set_num_threads(1)
    if args.episodes < 2:
        raise UsageError(f"--episodes must be at least 2 (an interval needs two), not {args.episodes}")
    teams = [load_team(t) for t in args.teams] if args.teams else [load_shipped(e) for e in args.env]
    reports = [team_report(t, args.episodes, mode) for t in teams for mode in args.executions]
    print(markdown(reports))
    if args.json:
        from marlguard.streams.artifacts import write_json

        write_json(args.json, reports, indent=1)
    return 0


def main(argv: list[str] | None = None) -> int:
    from marlguard.tools.commands.script import script_main

    return script_main("team_report", build_parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
