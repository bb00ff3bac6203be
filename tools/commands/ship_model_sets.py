"""Rebuilds the detector model sets of the shipped teams (a maintainer's command; tools/lab/ship_model_sets.py):

    python -m marlguard.tools.commands.ship_model_sets [--env spread deception] [--episodes 8800] [--epochs 2]
                                                      [--execution soft|sampled] [--out DIR]
                                                      [--models M1,M2] [--primary M] [--sets default,owner]
                                                      [--budget MODEL:KEY=VALUE,...]... [--no-budgets]
                                                      [--choice ATTACK:SETTING:RATE,...] [--choice-episodes N]
                                                      [--data DIR] [--merge PART...]

into DIR/<mode>/<env> (the default set) and DIR/owner/<mode>/<env> (the owner's policy_check set), default
out/model_sets under the working directory, fitted on data generated under that execution mode (default: the
generator's default). `make refresh-shipped` names detector/model_sets, the shipped folder, and so replaces
the shipped sets. A --budget replaces the shipped budget of its model (keys: epochs, clean_episodes, or any
parameter of the model's class, e.g. random_forest:trees=20,depth=10). With --merge PART... nothing is fitted:
the default set is merged from the sets PART/<mode>/<env>, fitted apart on the same data (each PART made by
this command with --models and --sets default), and its primary chosen as a set fitted whole chooses it.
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
                   help="the sets go to OUT/<mode>/<env> and OUT/owner/<mode>/<env> (default out/model_sets; "
                        "detector/model_sets: the shipped ones)")
    p.add_argument("--models", default=None,
                   help="comma-separated models of the default set (default: the mode's, as shipped)")
    p.add_argument("--primary", default=None,
                   help="the model whose flag is the verdict (default: chosen on the --choice validation episodes)")
    p.add_argument("--sets", default="default,owner", help="which sets: default, owner or both (default both)")
    p.add_argument("--budget", action="append", default=[], metavar="MODEL:KEY=VALUE,...",
                   help="a model's training budget, replacing its shipped one (repeatable)")
    p.add_argument("--no-budgets", action="store_true", help="no shipped budget: every model gets --epochs and all data")
    p.add_argument("--choice", default=None, metavar="ATTACK:SETTING:RATE,...",
                   help="attacked validation cells that choose the primary (default timed:white:0.25,"
                        "counterfactual:black:0.25; 'none': by rank)")
    p.add_argument("--choice-episodes", type=int, default=None,
                   help="episodes of each --choice cell (default max(50, episodes / 20))")
    p.add_argument("--data", default=None, help="keep the datasets in DATA and reuse them (default: a temporary folder)")
    p.add_argument("--merge", nargs="+", default=[], metavar="PART",
                   help="no fit: the default set merges the sets PART/<mode>/<env> fitted apart on the same data "
                        "(e.g. the likelihood in one process, the other models in another)")
    return p


def parse_budgets(texts: list[str], shipped: dict, none: bool) -> dict:
    """MODEL:KEY=VALUE,... flags over the shipped budgets (``none``: over no budget)."""
    from marlguard.detector.modelsets.budget import ModelBudget
    from marlguard.streams.errors import UsageError

    budgets = {} if none else dict(shipped)
    for text in texts:
        name, _, pairs = text.partition(":")
        fields: dict = {"params": {}}
        for pair in filter(None, pairs.split(",")):
            key, eq, value = pair.partition("=")
            if not eq:
                raise UsageError(f"--budget {text!r}: expected MODEL:KEY=VALUE,...")
            target = fields if key in ("epochs", "clean_episodes") else fields["params"]
            target[key] = _number(value)
        budgets[name] = ModelBudget(**fields)
    return budgets


def _number(text: str):
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def parse_choice(text: str | None, default: tuple) -> tuple:
    from marlguard.streams.errors import UsageError

    if text is None:
        return default
    if text == "none":
        return ()
    cells = []
    for cell in text.split(","):
        parts = cell.split(":")
        if len(parts) != 3:
            raise UsageError(f"--choice {cell!r}: expected ATTACK:SETTING:RATE")
        cells.append((parts[0], parts[1], float(parts[2])))
    return tuple(cells)


def run(args) -> int:
    import torch

    from marlguard.tools.lab.ship_model_sets import ShipConfig, ship_model_sets, shipped_budgets

    torch.set_num_threads(1)
    models = tuple(m.strip() for m in args.models.split(",") if m.strip()) if args.models else None
    cfg = ShipConfig(tuple(args.env), args.epochs, args.episodes, args.out, args.execution, models, args.primary,
                     parse_budgets(args.budget, shipped_budgets(), args.no_budgets),
                     parse_choice(args.choice, ShipConfig.choice), args.choice_episodes,
                     tuple(s.strip() for s in args.sets.split(",") if s.strip()), args.data, tuple(args.merge))
    for folder in ship_model_sets(cfg):
        print(folder)
    return 0


if __name__ == "__main__":
    from marlguard.tools.commands.script import script_main

    sys.exit(script_main("ship_model_sets", build_parser(), run))
