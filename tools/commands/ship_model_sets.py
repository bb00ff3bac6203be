"""Rebuilds the detector model sets of the shipped teams (a maintainer's command; tools/lab/ship_model_sets.py):

    python -m marlguard.tools.commands.ship_model_sets [--env spread deception] [--episodes 8800] [--epochs 2]
                                                      [--execution soft|sampled] [--out DIR]
                                                      [--models M1,M2] [--primary M]

into DIR/<mode>/<env> (default out/model_sets under the working directory), fitted on data generated under
that execution mode (default: the generator's default). `make refresh-shipped` names
detector/model_sets, the shipped folder, and so replaces the shipped sets.
"""

from __future__ import annotations

import argparse
import sys


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m marlguard.tools.commands.ship_model_sets", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", nargs="+", default=["spread", "deception"], choices=["spread", "deception"])
    p.add_argument("--epochs", type=int, default=2)
    p.add_argument("--episodes", type=int, default=8800)
    from marlguard.generator.rollout.execution import DEFAULT_EXECUTION, EXECUTIONS

    p.add_argument("--execution", default=DEFAULT_EXECUTION, choices=EXECUTIONS,
                   help=f"how the generator executes the team in the training and validation data (default "
                        f"{DEFAULT_EXECUTION})")
    p.add_argument("--out", default="out/model_sets",
                   help="the sets go to OUT/<mode>/<env> (default out/model_sets; detector/model_sets: the "
                        "shipped ones)")
    p.add_argument("--models", default=None,
                   help="comma-separated models of each set (default: the default models, as shipped)")
    p.add_argument("--primary", default=None, help="the model whose flag is the verdict (default: by primary_rank)")
    return p


def run(args) -> int:
    import torch

    from marlguard.tools.lab.ship_model_sets import ShipConfig, ship_model_sets

    torch.set_num_threads(1)
    models = tuple(m.strip() for m in args.models.split(",") if m.strip()) if args.models else None
    cfg = ShipConfig(tuple(args.env), args.epochs, args.episodes, args.out, args.execution, models, args.primary)
    for folder in ship_model_sets(cfg):
        print(folder)
    return 0


if __name__ == "__main__":
    from marlguard.tools.commands.script import script_main

    sys.exit(script_main("ship_model_sets", build_parser(), run))
