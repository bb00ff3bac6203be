"""`marlguard bench`: the toolkit's speed, each figure beside a baseline measured in the same run."""

from __future__ import annotations


def add_parser(sub) -> None:
    p = sub.add_parser("bench", help="print the speed table (codec, transport) with baselines",
                       description="Measures codec cost per record and steps/s through a router between two "
                       "processes, beside raw Zenoh with the same payload size (the ceiling).")
    p.add_argument("--quick", action="store_true", help="fewer repetitions (about 20 s)")
    p.add_argument("--listen", default="tcp/127.0.0.1:7460", metavar="EP", help="router endpoint for the benchmark")
    p.set_defaults(func=run)


def run(args) -> int:
    from .bench_streams import run_streams_bench

    run_streams_bench(args.listen, quick=args.quick)
    return 0
