"""`marlguard reproduce`: every table and figure of the results documents, regenerated in-process.

Runs, with the documents' own commands, seeds and episode counts: the shipped teams' clean metrics, the
sweep of generator/RESULTS.md (and its Table 2 at T = 50), and the detector evaluation of detector/RESULTS.md
(both environments, and the adversarial policy's own run), into --out; the tables of a full run are compared
with the shipped copies byte for byte (OUT/reproduce.json says which match). The expected time is printed
first: an estimate from the episode counts. --quick runs every part on a few episodes, as a smoke test.
Trained artifacts are used as shipped, never retrained.
"""

from __future__ import annotations

import argparse
import sys


def add_parser(sub) -> None:
    from marlguard.tools.commands.execution_flag import add_execution_flag

    p = sub.add_parser("reproduce", help="regenerate every table and figure of the results documents",
                       description=__doc__.split("\n\n", 1)[1], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", metavar="DIR", default="out/reproduce",
                   help="where the results go (default out/reproduce under the working directory)")
    p.add_argument("--quick", action="store_true", help="every part on a few episodes (a smoke test, under a minute)")
    add_execution_flag(p)
    p.set_defaults(func=run)


def run(args) -> int:
    import torch

    from marlguard.tools.lab.reproduce import ReproduceConfig, expected, reproduce

    torch.set_num_threads(1)
    cfg = ReproduceConfig(out=args.out, quick=args.quick, execution=args.execution)
    print(expected(cfg), flush=True)
    done = reproduce(cfg)
    for part in done.parts:
        same = part.get("same_as_shipped")
        check = "" if same is None else "; " + ", ".join(f"{name} {'identical to' if ok else 'differs from'} the "
                                                           "shipped copy" for name, ok in same.items())
        print(f"{part['name']}: {len(part['files'])} files in {part['folder']} in {part['seconds']:.0f} s "
              f"(expected {part['expected_s']:.0f} s){check}")
    print(f"marlguard reproduce: done in {done.seconds:.0f} s; {args.out}/reproduce.json lists every part", file=sys.stderr)
    return 0
