"""``marlguard recon``: reconnaissance episodes -> the black-box attacker's models, with held-out figures.

Registered by tools/cli.py through ``add_parser(sub)``; the subparser's ``func`` is ``run``.
"""

from __future__ import annotations

import argparse
import shlex
import sys

_HELP = """\
Play the shipped (or given) team clean on the `reconnaissance` seed range, keep only observations and
executed actions, and train the black-box attacker's models on them: the multi-head LSTM behavioural-cloning
replica of every agent (paper Fig. 2) and a transition model of the next joint observation. The last
--held-out episodes (disjoint seeds) are kept out of training and give the held-out figures (argmax/argmin
agreement and KL to the true policy, which only this report reads; transition MSE vs copy-last). Writes
OUT/models.pt (state dicts) and OUT/manifest.json (command, seed, episodes, wall time, figures, team id,
sha256). Uses one torch thread.
"""


def add_parser(sub) -> argparse.ArgumentParser:
    from marlguard.tools.commands.execution_flag import add_execution_flag

    p = sub.add_parser("recon", help="train the black-box attacker's models from reconnaissance episodes",
                       description=_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", choices=("spread", "deception"), required=True)
    p.add_argument("--team", metavar="PATH", help="team directory (default: the shipped team of --env)")
    p.add_argument("--episodes", type=int, default=8000, help="training episodes (default 8000)")
    p.add_argument("--held-out", type=int, default=400, help="held-out episodes after them (default 400)")
    p.add_argument("--bc-epochs", type=int, default=None, help="behavioural-cloning epochs")
    p.add_argument("--transition-epochs", type=int, default=None, help="transition-model epochs")
    p.add_argument("--logit-weight", type=float, default=None,
                   help="weight of the log-probability match in the cloning loss (ranks unlikely actions)")
    p.add_argument("--seed", type=int, default=0, help="initialisation and minibatch seed (default 0)")
    p.add_argument("--out", required=True, help="output directory")
    add_execution_flag(p)
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    import torch

    from marlguard.generator.blackbox import FitConfig
    from marlguard.generator.blackbox.build import ReconJob, reconnoitre
    from marlguard.generator.maddpg.team import load_shipped, load_team

    torch.set_num_threads(1)
    cfg = FitConfig(seed=args.seed)
    cfg.bc_epochs = args.bc_epochs if args.bc_epochs is not None else cfg.bc_epochs
    cfg.transition_epochs = args.transition_epochs if args.transition_epochs is not None else cfg.transition_epochs
    cfg.logit_weight = args.logit_weight if args.logit_weight is not None else cfg.logit_weight
    command = "marlguard " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if "recon" in sys.argv[1:] else \
        f"marlguard recon --env {args.env} --episodes {args.episodes} --seed {args.seed} --out {args.out} " \
        f"--execution {args.execution}"
    team = load_team(args.team, env=args.env) if args.team else load_shipped(args.env)
    man = reconnoitre(team, ReconJob(args.out, args.episodes, args.held_out, cfg, command, args.execution))
    figures = man["heldout"]
    print(f"black-box models for team {man['team_id'][:16]} written to {args.out} in {man['wall_time_s']:.0f} s: "
          f"replica argmax agreement {figures['mean_argmax_agreement']:.3f}, KL {figures['mean_kl_true_replica']:.3f}, "
          f"transition MSE {figures['transition_mse']:.2e} vs copy-last {figures['copy_last_mse']:.2e}")
    return 0
