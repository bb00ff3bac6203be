"""`marlguard generate`: run a team (under an attack) over many episodes, to Parquet and/or Zenoh."""

from __future__ import annotations

import sys
import time

from tqdm import tqdm

from marlguard.streams.datasets.dataset import DatasetWriter, check_writable
from marlguard.streams.seeds import SEED_RANGES, range_of, seed_range


def add_parser(sub) -> None:
    from marlguard.generator.attacks import ATTACKS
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
    p.add_argument("--out", metavar="FILE.parquet", help="write a dataset here")
    p.add_argument("--publish", action="store_true", help="publish live over Zenoh (implied by --connect)")
    p.add_argument("--run", default=None,
                   help="run id on the wire and in the dataset (default ATTACK-SETTING-RATE-sSEED, unique per run)")
    p.add_argument("--shards", type=int, default=1, help="shard count S (default 1)")
    p.add_argument("--steps-per-s", type=float, default=0.0, help="pace live publishing (default: as fast as possible)")
    p.add_argument("--wait-detectors", type=float, default=0.0, metavar="S",
                   help="wait up to S seconds for detectors covering every shard before publishing")
    p.set_defaults(func=run)


def run(args) -> int:
    from marlguard.generator.attacks import attack_options, make_attack
    from marlguard.generator.maddpg.team import load_shipped, load_team
    from marlguard.generator.rollout.loop import RolloutConfig, rollout

    if not args.out and not (args.publish or args.connect):
        print("marlguard generate: error: nothing to do; give --out FILE and/or --connect EP", file=sys.stderr)
        return 2
    try:
        team = load_team(args.team) if args.team else load_shipped(args.env)
        if team.env != args.env:
            raise ValueError(f"{args.team}: a {team.env} team cannot play {args.env}")
        attack = make_attack(args.attack, args.rate, args.setting, args.compromised,
                             **attack_options(args.adversary).get(args.attack, {}))
        if attack.setting == "black":
            attack.use_replica(_blackbox(args, team))
        attack.ready(team)
    except ValueError as err:
        print(f"marlguard generate: error: {err}", file=sys.stderr)
        return 2
    if args.out:
        check_writable(args.out)
    seed = seed_range(args.seed_range).start if args.seed is None else args.seed
    if args.run is None:
        args.run = f"{args.attack}-{args.setting}-{args.rate:g}-s{seed}" if args.attack != "none" else f"clean-s{seed}"
    cfg = RolloutConfig(episodes=args.episodes, seed=seed, episode_len=args.episode_len, batch=args.batch,
                        run=args.run, n_shards=args.shards, backend=args.backend)
    sinks = _open_sinks(args, team, seed)
    t0 = time.perf_counter()
    try:
        with tqdm(total=args.episodes, unit="ep", desc="generate", file=sys.stderr, disable=None) as bar:
            for batch in rollout(team, attack, cfg):
                for sink in sinks:
                    sink.add(batch)
                bar.update(batch.size)
    except BaseException:
        for sink in sinks:
            sink.abort()
        raise
    for sink in sinks:
        sink.close()
    elapsed = time.perf_counter() - t0
    print(f"marlguard generate: {args.episodes} episodes ({args.episodes * args.episode_len} steps) in "
          f"{elapsed:.2f} s" + (f", wrote {args.out}" if args.out else ""), file=sys.stderr)
    return 0


def _blackbox(args, team):
    """The black-box models of ``team`` (refused when made for another team)."""
    from marlguard.tools.commands.calibrate import load_replica

    return load_replica(team, args.blackbox, args.compromised)


def _open_sinks(args, team, seed: int) -> list:
    sinks = []
    if args.out:
        seeds = range_of(seed)
        sinks.append(DatasetSink(DatasetWriter(args.out, args.env, team.team_id, seeds.name if seeds else "unknown",
                                               extra={"created_by": " ".join(sys.argv)})))
    if args.publish or args.connect:
        from marlguard.generator.rollout.publish import PublishConfig, ZenohSink
        from marlguard.tools.commands.zenoh_flags import client_settings

        sinks.append(ZenohSink(PublishConfig(client_settings(args), args.env, args.run, args.shards,
                                             args.steps_per_s, args.wait_detectors)))
    return sinks


class DatasetSink:
    def __init__(self, writer: DatasetWriter):
        self.writer = writer

    def add(self, batch) -> None:
        self.writer.add_columns(batch.columns())
        for info in batch.episode_infos():
            self.writer.add_episode(info)

    def close(self) -> None:
        self.writer.close()

    def abort(self) -> None:
        self.writer.abort()
