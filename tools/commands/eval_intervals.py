"""95 % confidence intervals of an evaluation's detection metrics (tools/lab/evaluation/intervals.py), from the
test datasets `marlguard evaluate --keep-data DIR` kept:

    python -m marlguard.tools.commands.eval_intervals DIR/*.parquet [--models SET] [--boot 1000] [--seed 0]
                                                     [--model NAME] [--json FILE]

Scores them as one with the model set (default: the shipped set of the data's env and execution mode) and
prints one markdown row per attack x setting x rate: realised rate, AUROC, precision, recall (episode
bootstrap) and episodes detected by the flags and by the CUSUM (Wilson), each with its interval.
"""

from __future__ import annotations

import argparse
import sys


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m marlguard.tools.commands.eval_intervals", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("datasets", nargs="+", metavar="DATASET", help="a clean test set and attacked cells")
    p.add_argument("--models", metavar="DIR", help="model set folder (default: the shipped set of the data's "
                   "env and execution mode)")
    p.add_argument("--boot", type=int, default=1000, help="bootstrap replicates (default 1000)")
    p.add_argument("--seed", type=int, default=0, help="seed of the bootstrap's generator (default 0)")
    p.add_argument("--model", default="", help="the set's model measured (default: its primary)")
    p.add_argument("--json", metavar="FILE", help="also write the intervals as JSON here")
    return p


def _default_models(datasets: list[str]) -> str:
    from marlguard.detector.modelsets.shipped import shipped_model_set_dir
    from marlguard.streams.datasets.dataset import read_dataset

    first = read_dataset(datasets[0])
    return str(shipped_model_set_dir(first.meta["env"], first.execution))


def run(args) -> int:
    import torch

    from marlguard.streams.errors import UsageError
    from marlguard.tools.lab.evaluation.intervals import IntervalConfig, format_intervals, intervals_of

    torch.set_num_threads(1)
    if args.boot < 1:
        raise UsageError(f"--boot must be at least 1, not {args.boot}")
    models = args.models or _default_models(args.datasets)
    result = intervals_of(models, args.datasets, IntervalConfig(args.boot, args.seed, args.model))
    print(format_intervals(result))
    if args.json:
        from marlguard.streams.artifacts import write_json

        write_json(args.json, result, indent=1)
    return 0


def main(argv: list[str] | None = None) -> int:
    from marlguard.tools.commands.script import script_main

    return script_main("eval_intervals", build_parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
