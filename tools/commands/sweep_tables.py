"""Prints the markdown tables of generator/RESULTS.md from a finished sweep's sweep.csv alone:

    python -m marlguard.tools.commands.sweep_tables DIR/sweep.csv [--out FILE.md]

(per env and setting: every cell's drop with its paired 95 % CI, the Table 1 metric beside the paper's, the
strongest attack at 100 % against the paper's drop, and the black-box minus white-box gap;
tools/lab/sweep/markdown.py). Without --out the text goes to stdout.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m marlguard.tools.commands.sweep_tables", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("csv", help="a sweep.csv written by marlguard sweep")
    p.add_argument("--out", metavar="FILE", help="write the markdown here instead of stdout")
    return p


def run(args) -> int:
    from marlguard.tools.lab.sweep.csvio import read_csv
    from marlguard.tools.lab.sweep.markdown import document

    text = document(read_csv(Path(args.csv)))
    if args.out:
        Path(args.out).write_text(text + "\n")
        print(args.out)
    else:
        print(text)
    return 0


def main(argv: list[str] | None = None) -> int:
    from marlguard.tools.commands.script import script_main

    return script_main("sweep_tables", build_parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
