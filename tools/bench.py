"""`marlguard bench`: the toolkit's speed, each figure beside a baseline measured in the same run."""

from __future__ import annotations


def add_parser(sub) -> None:
    p = sub.add_parser("bench", help="print the speed table (codec, transport, generator) with baselines",
                       description="Measures codec cost per record; steps/s through a router between two "
                       "processes beside raw Zenoh with the same payload size (the ceiling); and generating "
                       "episodes to Parquet beside a plain mpe2 loop with per-agent batch-1 policy calls.")
    p.add_argument("--quick", action="store_true", help="fewer repetitions (about 20 s)")
    p.add_argument("--listen", default="tcp/127.0.0.1:7460", metavar="EP", help="router endpoint for the benchmark")
    p.set_defaults(func=run)


def run(args) -> int:
    from .bench_generator import run_generator_bench
    from .bench_streams import run_streams_bench

    run_streams_bench(args.listen, quick=args.quick)
    run_generator_bench(quick=args.quick)
    return 0
