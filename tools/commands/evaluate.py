"""`marlguard evaluate`: a model set tested on every attack x setting x rate, beside the paper's Table 3.

The evaluation protocol (tools/lab/evaluation/protocol.py): the supervised models saw clean +
randomly-timed white-box 50 % episodes only, so every other cell measures generalisation. Each cell gets
its own test episodes from the detector_test seed range (disjoint from training and validation), plus one
clean test set whose false-positive rate every cell reports; thresholds are the model set's (calibrated on
clean validation data), and recall at 1 % and 20 % clean FPR stands beside the paper's Table 3 at thresholds
from clean validation episodes.
"""

from __future__ import annotations

import sys

from marlguard.tools.lab.evaluation.protocol import DEFAULT_RATES  # a light module: --help imports no torch


def add_parser(sub) -> None:
    from marlguard.tools.commands.execution_flag import add_execution_flag, add_secret_flag

    p = sub.add_parser("evaluate", help="test a model set on every attack x setting x rate (the paper's Table 3)",
                       description=__doc__.split("\n\n")[1].replace("\n", " "))
    p.add_argument("--env", default="spread", choices=["spread", "deception"])
    p.add_argument("--models", metavar="DIR", help="model set folder, or owner: the shipped owner's set (default: the "
                   "shipped set of --env and --execution; one fitted on the other mode is refused)")
    p.add_argument("--episodes", type=int, default=400, help="test episodes per cell (default 400)")
    p.add_argument("--attacks", default=None, help="comma-separated (default: every registered attack)")
    p.add_argument("--settings", default="white,black", help="comma-separated (default white,black)")
    p.add_argument("--rates", default=",".join(str(r) for r in DEFAULT_RATES), help="comma-separated rates")
    p.add_argument("--out", metavar="DIR", help="write evaluation.json and evaluation.md here")
    p.add_argument("--keep-data", metavar="DIR", help="keep the generated test datasets here")
    p.add_argument("--force", action="store_true",
                   help="score with a model set fitted on the other execution mode anyway (as score --force)")
    p.add_argument("--blackbox", metavar="DIR", help="the black-box attacker's models (default: the shipped ones)")
    p.add_argument("--bootstrap", type=int, default=1000, metavar="N",
                   help="replicates of the paired bootstrap of the reference table (default 1000)")
    p.add_argument("--validation-episodes", type=int, default=2200, metavar="N",
                   help="clean validation episodes (detector_validation seeds, from their start) that set the "
                        "thresholds of the operating points at 1 %% and 20 %% clean FPR (default 2200, the shipped "
                        "sets' own; 0: none)")
    add_execution_flag(p)
    add_secret_flag(p)
    p.set_defaults(func=run)


def rates_of(text: str, flag: str = "--rates") -> tuple[float, ...]:
    """Comma-separated rates; UsageError naming ``flag`` when one is not a number."""
    from marlguard.streams.errors import UsageError

    try:
        return tuple(float(r) for r in text.split(",") if r)
    except ValueError:
        raise UsageError(f"{flag}: {text!r} is not a comma-separated list of numbers") from None


def run(args) -> int:
    import torch

    from marlguard.tools.commands.execution_flag import secret_of
    from marlguard.tools.lab.evaluation.protocol import EvaluationConfig, evaluate

    torch.set_num_threads(1)
    cfg = EvaluationConfig(env=args.env, models=args.models, episodes=args.episodes,
                           attacks=tuple(args.attacks.split(",")) if args.attacks else None,
                           settings=tuple(args.settings.split(",")), rates=rates_of(args.rates),
                           keep_data=args.keep_data, out=args.out, execution=args.execution,
                           secret=secret_of(args), force=args.force, replicates=args.bootstrap,
                           blackbox=args.blackbox, validation_episodes=args.validation_episodes)
    done = evaluate(cfg)
    print(done.text)
    if done.written:
        print(f"marlguard evaluate: wrote {' and '.join(str(p) for p in done.written)}", file=sys.stderr)
    return 0
