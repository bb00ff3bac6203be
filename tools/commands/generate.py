"""`marlguard generate`: run a team (under an attack) over many episodes, to Parquet and/or Zenoh."""

from __future__ import annotations

import sys

from marlguard.streams.seeds import SEED_RANGES


def add_parser(sub) -> None:
    from marlguard.generator.attacks import ATTACKS
    from marlguard.tools.commands.execution_flag import add_execution_flag, add_secret_flag
    from marlguard.tools.commands.zenoh_flags import add_zenoh_flags

    p = sub.add_parser("generate", help="run episodes of a shipped team, clean or attacked, to Parquet / Zenoh",
                       description="Runs a trained team batched over many worlds (numpy twin; --backend mpe2 "
                       "for the reference), labels every step with truth, and writes a Parquet dataset "
                       "(--out) and/or publishes the episodes live (--connect). Episode k uses seed "
                       "SEED + k: runs are reproducible record for record.")
    add_zenoh_flags(p)
    p.add_argument("--env", default="spread", choices=["spread", "deception"])
    p.add_argument("--team", metavar="PATH", help="team checkpoint (default: the shipped team of --env)")
    p.add_argument("--attack", default="none", choices=sorted(ATTACKS), help="attack (default none)")
    p.add_argument("--setting", default="white", choices=["white", "black"],
                   help="white: the attack reads the true policy; black: the black-box models (default white)")
    p.add_argument("--blackbox", metavar="DIR", default=None,
                   help="black-box models (marlguard recon) for --setting black (default: the shipped ones of --env)")
    p.add_argument("--adversary", metavar="DIR", default=None,
                   help="adversarial policies (marlguard train-adversary) for --attack adversarial "
                        "(default: the shipped ones of --env)")
    p.add_argument("--rate", type=float, default=0.0, help="requested attack rate in [0, 1] (default 0)")
    p.add_argument("--compromised", type=int, default=None, metavar="AGENT",
                   help="index of the compromised agent (default: 0 in spread, the first good agent in deception)")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed-range", default="demo", choices=sorted(SEED_RANGES),
                   help="seed range the episodes come from (default demo)")
    p.add_argument("--seed", type=int, default=None, help="first episode seed (default: the start of --seed-range)")
    p.add_argument("--episode-len", type=int, default=25)
    p.add_argument("--batch", type=int, default=512, help="worlds stepped together (default 512)")
    p.add_argument("--backend", default="twin", choices=["twin", "mpe2"])
    add_execution_flag(p)
    add_secret_flag(p)
    p.add_argument("--out", metavar="DIR", help="write a dataset folder here (streams/DATASET.md)")
    p.add_argument("--publish", action="store_true", help="publish live over Zenoh (implied by --connect)")
    p.add_argument("--run", default=None,
                   help="run id on the wire and in the dataset (default: run- and 16 hex digits keyed by the run "
                        "secret from the run's settings: the same run gets the same id, which names no attack, "
                        "setting or rate)")
    p.add_argument("--shards", type=int, default=1, help="shard count S (default 1)")
    p.add_argument("--steps-per-s", type=float, default=0.0, help="pace live publishing (default: as fast as possible)")
    p.add_argument("--wait-detectors", type=float, default=0.0, metavar="S",
                   help="wait up to S seconds for detectors covering every shard before publishing")
    p.set_defaults(func=run)


def run(args) -> int:
    from marlguard.tools.commands.execution_flag import secret_of
    from marlguard.tools.lab.generate import GenerateConfig, generate_dataset

    publish = None
    if args.publish or args.connect:
        from marlguard.tools.commands.zenoh_flags import client_settings

        publish = client_settings(args)
    cfg = GenerateConfig(env=args.env, attack=args.attack, rate=args.rate, setting=args.setting, team=args.team,
                         blackbox=args.blackbox, adversary=args.adversary, compromised=args.compromised,
                         episodes=args.episodes, seed_range=args.seed_range, seed=args.seed,
                         episode_len=args.episode_len, batch=args.batch, backend=args.backend, out=args.out,
                         run=args.run, shards=args.shards, publish=publish, steps_per_s=args.steps_per_s,
                         wait_detectors=args.wait_detectors, created_by=" ".join(sys.argv), execution=args.execution,
                         secret=secret_of(args))
    done = generate_dataset(cfg, progress=True)
    print(f"marlguard generate: {done.episodes} episodes ({done.steps} steps) in {done.seconds:.2f} s"
          + (f", wrote {args.out}" if args.out else ""), file=sys.stderr)
    return 0
