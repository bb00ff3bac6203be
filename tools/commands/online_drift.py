"""Issue 15's drift and poisoning experiment (tools/lab/online_drift.py): online learning on a stream of the
other execution mode, learning against a frozen copy of the same set:

    python -m marlguard.tools.commands.online_drift DIR [--clean 600] [--per-attacked 4] [--rate 0.1]
                                                   [--block 100] [--stream-execution soft]
                                                   [--seeds test] [--rates fit,0.001]
                                                   [--json FILE]

Generates (into DIR, reused when present) the soft stream's clean and stealthy episodes, replays online
learning over them with the shipped sampled set and prints, per learning model and block of the stream, the
clean-episode false-alarm rate and the recall on the attacked episodes, frozen and learning.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m marlguard.tools.commands.online_drift", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("folder", metavar="DIR", help="where the stream's datasets are written (reused when present)")
    p.add_argument("--clean", type=int, default=600, help="clean episodes of the stream (default 600)")
    p.add_argument("--per-attacked", type=int, default=4, help="clean episodes per attacked one (default 4)")
    p.add_argument("--rate", type=float, default=0.1, help="the stealthy attack's rate (default 0.1)")
    p.add_argument("--block", type=int, default=100, help="clean episodes per reported block (default 100)")
    p.add_argument("--stream-execution", choices=["soft", "sampled"], default="soft",
                   help="the stream's execution mode (default soft: the drift; sampled: the set's own mode)")
    p.add_argument("--seeds", choices=["test", "validation"], default="test",
                   help="test seeds (the report) or validation seeds (where the online step is chosen)")
    p.add_argument("--rates", default="fit,0.001", help="comma-separated online steps of online_linear to "
                   "replay, each with both gates; fit: the fit's own (default fit,0.001)")
    p.add_argument("--json", metavar="FILE", help="also write the rows as JSON here")
    return p


def _variants(text: str) -> tuple:
    from marlguard.streams.errors import UsageError

    try:
        rates = [None if r == "fit" else float(r) for r in text.split(",")]
    except ValueError:
        raise UsageError(f"--rates {text!r}: comma-separated numbers or fit") from None
    return tuple((gate, lr) for lr in rates for gate in ("verdicts", "own"))


def run(args) -> int:
    import torch

    from marlguard.streams.errors import UsageError
    from marlguard.tools.lab.online_drift import DriftConfig, format_drift, run_drift

    torch.set_num_threads(1)
    if args.clean < 1 or args.per_attacked < 1 or args.block < 1:
        raise UsageError("--clean, --per-attacked and --block must be positive")
    result = run_drift(DriftConfig(args.folder, clean=args.clean, clean_per_attacked=args.per_attacked,
                                   rate=args.rate, block=args.block,
                                   stream_execution=args.stream_execution, seeds=args.seeds,
                                   variants=_variants(args.rates)))
    print(format_drift(result))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"model_set": result.model_set, "judged_normal": result.judged_normal,
                       "attacked_judged_normal": result.attacked_judged_normal,
                       "rows": [asdict(r) for r in result.rows],
                       "auroc": [{"variant": v, "model": m, "first_half": a[0], "second_half": a[1]}
                                 for (v, m), a in result.auroc.items()]}, f, indent=1)
    return 0


def main(argv: list[str] | None = None) -> int:
    from marlguard.tools.commands.script import script_main

    return script_main("online_drift", build_parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
