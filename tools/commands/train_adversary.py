"""``marlguard train-adversary``: train the adversarial policy of the compromised agent (white or black box).

Registered by tools/cli.py through ``add_parser(sub)``; the subparser's ``func`` is ``run``.
"""

from __future__ import annotations

import argparse
import shlex
import sys

_HELP = """\
Train the compromised agent's adversarial policy against a team by PPO, teammates frozen, and write
OUT/<setting>-agent<m>.pt with its entry in OUT/manifest.json (command, seed, config, wall time, the
training curve, team id, sha256).

  white  the true world and the true team reward (the adversary minimises the team return);
  black  episodes imagined in the attacker's learned models (--blackbox, default the shipped ones), started
         from reconnaissance observations; the objective is a surrogate (the teammates' replica KL off their
         clean course, or with --objective deviation how far they are displaced from it), no true reward;
         with --objective own-reward, played instead in the real environment as the compromised agent on
         the reward that agent receives (query access), ranking the primitives with the replica: nothing
         of the team's policy or the world's state is read.

Each training episode draws its attack rate from U[0.1, 1] and fires per step with that
probability, as the `adversarial` attack does at run time, so one policy serves every rate. Afterwards the
real damage is measured (the team's true return on held-out `adversary_training` seeds, at rates 0.25, 0.5,
1, beside the least-preferred randomly-timed attack on the same episodes) and kept in the manifest: for the
black-box policy that is our measurement, not the attacker's. Uses one torch thread; a progress bar shows
the objective per iteration; checkpoints are written every 25 iterations.
"""


def add_parser(sub) -> argparse.ArgumentParser:
    from marlguard.generator.adversary import PPOConfig
    from marlguard.tools.commands.execution_flag import add_execution_flag

    d = PPOConfig()
    p = sub.add_parser("train-adversary", help="train the adversarial policy of the compromised agent (PPO)",
                       description=_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", choices=("spread", "deception"), required=True)
    p.add_argument("--setting", choices=("white", "black"), required=True)
    p.add_argument("--team", metavar="PATH", help="team directory (default: the shipped team of --env)")
    p.add_argument("--compromised", type=int, default=None, metavar="AGENT",
                   help="the compromised agent (default: agent 0 in spread, the first good agent in deception)")
    p.add_argument("--blackbox", metavar="DIR", default=None,
                   help="the attacker's black-box models for --setting black (default: the shipped ones)")
    p.add_argument("--objective", choices=("kl", "deviation", "own-reward"), default=d.objective,
                   help="black-box: imagined in the learned models, the teammates' replica KL off their clean course "
                        "(kl) or how far they are displaced from it (deviation); or own-reward: played in the real "
                        "environment as the compromised agent on its own reward, ranking with the replica "
                        f"(default {d.objective}; white-box always uses the true team reward)")
    p.add_argument("--iterations", type=int, default=d.iterations, help=f"PPO iterations (default {d.iterations})")
    p.add_argument("--worlds", type=int, default=d.worlds, help=f"episodes per iteration (default {d.worlds})")
    p.add_argument("--lr", type=float, default=d.lr, help=f"Adam learning rate (default {d.lr})")
    p.add_argument("--seed", type=int, default=d.seed, help=f"seed (default {d.seed})")
    p.add_argument("--eval-episodes", type=int, default=1000,
                   help="held-out episodes per rate for the damage measured afterwards (default 1000; 0: skip)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (entries of others are kept)")
    add_execution_flag(p)
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    import torch

    from marlguard.generator.adversary import PPOConfig
    from marlguard.tools.lab.adversary import AdversaryJob, train_adversary

    torch.set_num_threads(1)
    command = "marlguard " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if "train-adversary" in sys.argv[1:] \
        else f"marlguard train-adversary --env {args.env} --setting {args.setting} --out {args.out} " \
             f"--execution {args.execution}"
    job = AdversaryJob(env=args.env, setting=args.setting, out=args.out, team=args.team, compromised=args.compromised,
                       blackbox=args.blackbox, eval_episodes=args.eval_episodes, command=command, execution=args.execution,
                       ppo=PPOConfig(iterations=args.iterations, worlds=args.worlds, lr=args.lr, seed=args.seed,
                                     objective=args.objective))
    done = train_adversary(job)
    print(f"adversarial policy ({args.setting}-box, agent {done.agent}) for team {done.team_id[:16]} written to "
          f"{args.out} in {done.manifest['wall_time_s']:.0f} s")
    for row in done.manifest.get("damage", []):
        print(f"  rate {row['rate']:.2f}: reward drop {row['adversarial_drop_pct']:.1f} % "
              f"(least-preferred random {row['random_drop_pct']:.1f} %)")
    return 0
