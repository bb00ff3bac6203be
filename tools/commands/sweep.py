"""`marlguard sweep`: every registered attack x setting x rate on a shipped team, to a CSV and PNG plots.

Every cell runs the same episodes (the ``sweeps`` seed range, episode k = seed start + k) as the clean
team and a random team, so each drop is a paired difference (generator/rollout/effect.py computes them):

    drop %     = (R_clean - R_attack) / |R_clean| x 100,   with the 95 % interval of the paired mean
    normalised = (R_clean - R_attack) / (R_clean - R_random)

A cell the generator refuses is a CSV row with a status instead of figures: "setting unavailable" (no
black-box models in this install, or --blackbox DIR not loadable), "rate unreachable" (the stealthy attack's
calibration table reaches less than rate 1; the sweep then also runs its highest reachable rate), "not
calibrated" (no threshold table for this team). Writes DIR/sweep.csv (the same bytes for the same sweep),
DIR/fig4_ENV_SETTING.png (team return vs realised attack rate, paper Fig. 4), DIR/table1_ENV.png (the
paper's Table 1 metric, ours beside the paper's) and DIR/manifest.json (the command, seeds, team ids, the
wall time of each cell, every file's sha256), and prints a Table 1-style summary.
"""

from __future__ import annotations

import sys


def add_parser(sub) -> None:
    import argparse

    from marlguard.tools.commands.execution_flag import add_execution_flag, add_secret_flag

    p = sub.add_parser("sweep", help="every attack x setting x rate: team return, drops and Table 1 metric, "
                       "to CSV + PNG plots", description=__doc__.split("\n\n", 1)[1],
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="all", choices=["spread", "deception", "all"],
                   help="environment (default all: both)")
    p.add_argument("--episodes", type=int, default=None,
                   help="episodes per cell (default 1000; 100 with --quick)")
    p.add_argument("--out", metavar="DIR", required=True, help="folder for sweep.csv and the PNG plots")
    p.add_argument("--attacks", default=None, help="comma-separated attacks (default: every registered one)")
    p.add_argument("--settings", default="white,black", help="comma-separated settings (default white,black)")
    p.add_argument("--rates", default=None,
                   help="comma-separated rates in [0, 1] (default 0,0.25,0.5,0.75,1; 0,0.5,1 with --quick)")
    p.add_argument("--quick", action="store_true",
                   help="a smoke run: 100 episodes, rates 0,0.5,1, no extra highest-reachable-rate cells")
    p.add_argument("--blackbox", metavar="DIR", default=None,
                   help="black-box models (marlguard recon) for the black-box cells (default: the shipped ones)")
    p.add_argument("--team", metavar="DIR", default=None,
                   help="a team directory (marlguard train) instead of the shipped team; needs a single --env")
    p.add_argument("--adversary", metavar="DIR", default=None,
                   help="adversarial policies (marlguard train-adversary) for the adversarial attack "
                        "(default: the shipped ones)")
    p.add_argument("--compromised", type=int, default=None, metavar="AGENT",
                   help="compromised agent (default: 0 in spread, the first good agent in deception)")
    p.add_argument("--episode-len", type=int, default=25, help="steps per episode (default 25)")
    add_execution_flag(p)
    add_secret_flag(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from marlguard.tools.commands.evaluate import rates_of
    from marlguard.tools.commands.execution_flag import secret_of
    from marlguard.tools.lab.sweep.run import SweepConfig, run_sweep

    cfg = SweepConfig(out=args.out, env=args.env, episodes=args.episodes, quick=args.quick,
                      attacks=tuple(a for a in args.attacks.split(",") if a) if args.attacks else None,
                      settings=tuple(s for s in args.settings.split(",") if s),
                      rates=rates_of(args.rates) if args.rates else None, blackbox=args.blackbox, team=args.team,
                      adversary=args.adversary, compromised=args.compromised, episode_len=args.episode_len,
                      execution=args.execution, secret=secret_of(args))
    done = run_sweep(cfg)
    for table in done.tables:
        print(table)
    print(done.summary, flush=True)
    print(f"marlguard sweep: {sum(r['status'] == 'ok' for r in done.rows)} cells in {done.seconds:.1f} s;"
          f" wrote {done.files[0]} and {len(done.files) - 1} figures in {args.out}", file=sys.stderr)
    return 0
