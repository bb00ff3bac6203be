"""`marlguard bench`: the toolkit's speed, each figure beside a baseline measured in the same run."""

from __future__ import annotations


def add_parser(sub) -> None:
    p = sub.add_parser("bench", help="print the speed table (codec, transport, generator, detector) with baselines",
                       description="Measures codec cost per record; steps/s through a router between two "
                       "processes beside raw Zenoh with the same payload size (the ceiling); generating "
                       "episodes to Parquet beside a plain mpe2 loop with per-agent batch-1 policy calls; the live "
                       "detector's sustained steps/s and publish-to-verdict latency at several loads (recordings "
                       "on); its two lanes with a set of every model (verdicts and full-lane scores timed "
                       "together); microseconds per step and steps/s of every detector model, offline scoring "
                       "rows/s and milliseconds per Rerun recording. `--only dataset` (minutes, never part of the whole "
                       "table): generating and scoring 200,000 episodes, peak memory beside 220,000 steps; `--only sweep` "
                       "(about two minutes): the full sweep's wall time, both envs, every attack x setting x rate; `--only "
                       "scoring` (minutes): offline scoring per model and through score_dataset, each fast form beside its "
                       "reference form (issue 14).")
    p.add_argument("--quick", action="store_true", help="fewer repetitions (about a minute)")
    p.add_argument("--only", choices=["streams", "generator", "detector", "lanes", "models", "dataset", "sweep", "scoring",
                                       "latency"],
                   help="run one part of the table (latency: only when asked for, where the fast lane's latency goes)")
    p.add_argument("--env", choices=["spread", "deception"], default="spread",
                   help="with --only scoring: the shipped set of this env (default spread)")
    p.add_argument("--listen", default="tcp/127.0.0.1:7460", metavar="EP", help="router endpoint for the benchmark")
    latency = p.add_argument_group("--only latency (tools/lab/bench/latency.py)")
    latency.add_argument("--rounds", type=int, default=4, help="rounds of 128 episodes a row")
    latency.add_argument("--variants", default="old,express,no-idle-wait,new", help="which, in turn")
    latency.add_argument("--loads", default="mf1000,mf5000,rm5000,mf20000",
                         help="mf<steps/s>: multi-frame messages, rm<steps/s>: one record a message")
    latency.add_argument("--repeat", type=int, default=1, help="cycle through the variants this many times")
    p.set_defaults(func=run)


def run(args) -> int:
    from marlguard.tools.lab.bench.dataset import run_dataset_bench
    from marlguard.tools.lab.bench.detector import run_detector_bench
    from marlguard.tools.lab.bench.generator import run_generator_bench
    from marlguard.tools.lab.bench.lanes import run_lanes_bench
    from marlguard.tools.lab.bench.models import run_models_bench
    from marlguard.tools.lab.bench.streams import run_streams_bench

    parts = {"streams": lambda: run_streams_bench(args.listen, quick=args.quick),
             "generator": lambda: run_generator_bench(quick=args.quick),
             "detector": lambda: run_detector_bench(args.listen, quick=args.quick),
             "lanes": lambda: run_lanes_bench(args.listen, quick=args.quick),
             "models": lambda: run_models_bench(quick=args.quick)}
    if args.only == "dataset":  # minutes of generating and scoring: only when asked for
        run_dataset_bench(quick=args.quick)
    if args.only == "sweep":  # the full sweep, about two minutes: only when asked for
        from marlguard.tools.lab.bench.generator import run_sweep_bench

        run_sweep_bench(quick=args.quick)
    if args.only == "latency":  # a variant a fresh detector: only when asked for
        from marlguard.tools.lab.bench.latency import run_latency_bench

        run_latency_bench(args.listen, args.rounds, args.variants, args.loads, args.repeat)
    if args.only == "scoring":  # minutes: every model twice over 220,000 windows, only when asked for
        from marlguard.tools.lab.bench.scoring import run_scoring_bench

        run_scoring_bench(quick=args.quick, env=args.env)
    for name, part in parts.items():
        if args.only in (None, name):
            part()
    return 0
