"""Redraws the PNG plots of a finished sweep from its sweep.csv alone, without rerunning it:

    python -m marlguard.tools.commands.sweep_plots DIR/sweep.csv [--out DIR]

(the figures of tools/lab/sweep/plots.py; --out defaults to the CSV's folder). Prints each file written.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    from marlguard.tools.lab.sweep.csvio import read_csv
    from marlguard.tools.lab.sweep.plots import plot_all

    p = argparse.ArgumentParser(prog="python -m marlguard.tools.commands.sweep_plots", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("csv", help="a sweep.csv written by marlguard sweep")
    p.add_argument("--out", metavar="DIR", help="where the PNGs go (default: beside the CSV)")
    args = p.parse_args(argv)
    try:
        rows = read_csv(Path(args.csv))
        for path in plot_all(rows, Path(args.out or Path(args.csv).parent)):
            print(path)
    except (OSError, ValueError) as err:  # a script of its own, not under cli.main: it says so itself
        print(f"sweep_plots: error: {args.csv}: {getattr(err, 'strerror', None) or err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
