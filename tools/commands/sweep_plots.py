"""Redraws the PNG plots of a finished sweep from its sweep.csv alone, without rerunning it:

    python -m marlguard.tools.commands.sweep_plots DIR/sweep.csv [--out DIR]

(the figures of tools/lab/sweep/plots.py; --out defaults to the CSV's folder). Prints each file written.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m marlguard.tools.commands.sweep_plots", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("csv", help="a sweep.csv written by marlguard sweep")
    p.add_argument("--out", metavar="DIR", help="where the PNGs go (default: beside the CSV)")
    return p


def run(args) -> int:
    from marlguard.tools.lab.sweep.csvio import read_csv
    from marlguard.tools.lab.sweep.plots import plot_all

    for path in plot_all(read_csv(Path(args.csv)), Path(args.out or Path(args.csv).parent)):
        print(path)
    return 0


def main(argv: list[str] | None = None) -> int:
    from marlguard.tools.commands.script import script_main

    return script_main("sweep_plots", build_parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
