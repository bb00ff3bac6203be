"""Fits the black-box attacker's linear action effect (generator/blackbox/action_effect.py) on fresh
reconnaissance episodes of the team the models in --models were made for, and records it beside them (a
maintainer script, not a subcommand):

    python -m marlguard.tools.commands.fit_action_effect --models generator/blackbox_models/sampled/deception \\
        --env deception --execution sampled [--episodes 2000]
"""

from __future__ import annotations

import argparse
import shlex
import sys


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m marlguard.tools.commands.fit_action_effect", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--models", required=True, help="the black-box models folder to record the effect in")
    p.add_argument("--env", required=True, choices=("spread", "deception"))
    p.add_argument("--execution", default="sampled", choices=("soft", "sampled"))
    p.add_argument("--episodes", type=int, default=2000, help="reconnaissance episodes (reconnaissance/fit seeds)")
    return p


def run(args) -> int:
    import logging

    from marlguard.generator.blackbox import collect, load_for_team
    from marlguard.generator.blackbox.action_effect import fit_effect
    from marlguard.generator.blackbox.store import save_effect
    from marlguard.generator.maddpg.team import load_shipped

    team = load_shipped(args.env)
    load_for_team(team, args.models, execution=args.execution)  # the models must be this team's and mode's
    effect = fit_effect(collect(team, args.episodes, execution=args.execution, progress=False))
    command = "python -m marlguard.tools.commands.fit_action_effect " + shlex.join(sys.argv[1:])
    entry = save_effect(effect, args.models, command)
    logging.getLogger(__name__).info("action effect of %s fitted on %d episodes (relative residual %.4f): %s",
                                     args.env, effect.episodes, effect.residual, entry["sha256"][:12])
    return 0


def main(argv: list[str] | None = None) -> int:
    from marlguard.tools.commands.script import script_main

    return script_main("fit_action_effect", build_parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
