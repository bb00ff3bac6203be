"""Damage at the alarm budget (issue 14): each attack's reward drop undefended, and defended by a model set's
episode alarms (the compromised agent restored from the step after its episode's alarm), on the sweeps seeds:

    python -m marlguard.tools.commands.alarm_budget --env spread [--models DIR] [--episodes 1000]
        [--cells random:white:0.25,counterfactual:white:0.25,...] [--out FILE.md]

(tools/lab/evaluation/alarm_budget.py). --models defaults to the shipped set of the env and execution mode.
Prints a markdown table: the clean episodes alarmed on the same seeds (the budget, Wilson 95 % CI), then per
cell the episodes with an override, alarmed, median delay, undefended and defended drop with paired 95 % CIs.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

DEFAULT_CELLS = ("random:white:0.25,random:black:0.25,timed:white:0.25,counterfactual:white:0.25,"
                 "counterfactual:black:0.25,stealthy:white:0.5,adversarial:white:0.25,matched:white:1")


def build_parser() -> argparse.ArgumentParser:
    from marlguard.tools.commands.execution_flag import add_execution_flag

    p = argparse.ArgumentParser(prog="python -m marlguard.tools.commands.alarm_budget", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", choices=("spread", "deception"), required=True)
    p.add_argument("--models", metavar="DIR", help="a model set (default: the shipped one of --env and the mode)")
    p.add_argument("--episodes", type=int, default=1000, help="episodes a cell (default 1000)")
    p.add_argument("--cells", default=DEFAULT_CELLS, help=f"attack:setting:rate,... (default {DEFAULT_CELLS})")
    p.add_argument("--out", metavar="FILE", help="also write the markdown here")
    add_execution_flag(p)
    return p


def _cells(text: str) -> list[tuple[str, str, float]]:
    from marlguard.streams.errors import UsageError

    out = []
    for part in text.split(","):
        bits = part.split(":")
        if len(bits) != 3:
            raise UsageError(f"--cells: {part!r} is not attack:setting:rate")
        try:
            out.append((bits[0], bits[1], float(bits[2])))
        except ValueError:
            raise UsageError(f"--cells: {part!r}: the rate {bits[2]!r} is not a number") from None
    return out


def run(args) -> int:
    from marlguard.detector.modelsets.model_set import load_model_set
    from marlguard.detector.modelsets.shipped import shipped_model_set_dir
    from marlguard.tools.lab.evaluation.alarm_budget import alarm_budget, budget_table

    cells = _cells(args.cells)
    ms = load_model_set(args.models or shipped_model_set_dir(args.env, args.execution))
    text = budget_table(alarm_budget(args.env, ms, cells, args.episodes, args.execution))
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")
    return 0


def main(argv: list[str] | None = None) -> int:
    from marlguard.tools.commands.script import script_main

    return script_main("alarm_budget", build_parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
