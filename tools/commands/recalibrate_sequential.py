"""Re-calibrates a model set's sequential detector to the per-agent CUSUM over a model's per-agent scores (a
maintainer's command; tools/lab/sequential_calibration.py), changing only the manifest's "sequential" entry:

    python -m marlguard.tools.commands.recalibrate_sequential --models DIR --clean DS [DS...]
        --attacked DS [DS...] [--alpha 0.01] [--confidence 0.95] [--base MODEL]

--clean: clean episodes of the detector_validation seeds (>= 2000) that set h so that the one-sided
--confidence Clopper-Pearson upper bound of their alarm rate is at most --alpha (0: at most --alpha of them
alarm); --attacked: attacked episodes of the same seed range that choose the increment (a drift quantile or a
mixture likelihood ratio). Test seeds are
refused. --base defaults to the set's primary (it must have per-agent scores: likelihood, policy_check).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m marlguard.tools.commands.recalibrate_sequential", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--models", metavar="DIR", required=True, help="the model set whose manifest is rewritten")
    p.add_argument("--clean", nargs="+", required=True, metavar="DS", help="clean validation datasets")
    p.add_argument("--attacked", nargs="+", required=True, metavar="DS", help="attacked validation datasets")
    p.add_argument("--alpha", type=float, default=0.01, help="clean validation episodes that may alarm (default 0.01)")
    p.add_argument("--confidence", type=float, default=0.95,
                   help="of the upper bound on the clean alarm rate (default 0.95; 0: the sample rate)")
    p.add_argument("--base", default=None, help="the model of the per-agent scores (default: the set's primary)")
    return p


def run(args) -> int:
    from marlguard.tools.lab.sequential_calibration import recalibrate

    command = "python -m marlguard.tools.commands.recalibrate_sequential " + " ".join(sys.argv[1:])
    seq = recalibrate(Path(args.models), [Path(p) for p in args.clean], [Path(p) for p in args.attacked],
                      args.alpha, args.base, command, args.confidence)
    inc = (f"drift quantile {seq.drift_quantile} (k {seq.k:.4f})" if seq.rho is None
           else f"mixture LR rho {seq.rho} lam {seq.lam}")
    print(f"{args.models}: {seq.statistic} over {seq.base}, {inc}, h {seq.h:.4f}, {seq.clean_episodes} clean "
          "validation episodes")
    return 0


def main(argv: list[str] | None = None) -> int:
    from marlguard.tools.commands.script import script_main

    return script_main("recalibrate_sequential", build_parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
