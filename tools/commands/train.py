"""``marlguard train``: train a MADDPG team on the numpy twin and write team.pt + manifest.json.

Registered by tools/cli.py through ``add_parser(sub)``; the subparser's ``func`` is ``run``.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from dataclasses import fields

from marlguard.streams.errors import UsageError

# Per-environment defaults that differ from TrainConfig's (chosen by measurement; see the shipped manifests).
ENV_DEFAULTS: dict[str, dict] = {
    "spread": {},
    # "soft" execution caps |u_x| + |u_y| at 5, which keeps coop_dist above 0.163 even for a scripted
    # nearest-agent rule (0.165); a gain of 2 lets the team push diagonally at full force.
    "deception": {"action_gain": 2.0, "episodes": 72_000},
}

_HELP = """\
Train a MADDPG team (Lowe et al. 2017) for `spread` (cooperative navigation, 3 agents) or `deception`
(physical deception, 2 good agents + the adversary, which is trained too) on marlguard's vectorised numpy twin
of mpe2. Policies are softmaxes pi(a|o) over the 5 action primitives; the executed continuous action is
min(1, gain * pi) (gain 1 for spread: the probability vector itself; gain 2 for deception, so a team can push
diagonally at full force). Agents of one role share an actor and a centralised critic; TD3 twin critics,
5-step returns and rotation/reflection/landmark-relabelling augmentation of replayed rows (see --set). Progress lines report the
validation metrics; the best checkpoint (by validation) is kept, evaluated on 1000 episodes of the
team_evaluation seed range, and written to OUT/team.pt with OUT/manifest.json (command, seed, episodes,
updates, wall time, metrics, sha256 = the team id). Uses one torch thread.

Fine-tuning: --init TEAM_DIR starts from a trained team (its actors; its critics where it saved critics.pt,
otherwise a critic warm-up of --set critic_warmup_updates=N critic-only updates under the frozen actors; the
shipped teams have none). --execution sampled trains, validates and selects with the one-hot draws
e_K, K ~ pi(.|o), that a sampled run executes, at the training temperature 1 (no sharpening), with the
straight-through one-hot relaxation in the MADDPG update; the final report gives both modes. The manifest
records the mode (trained_execution) and the init team (init_team_id).
"""


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("train", help="train a MADDPG team", description=_HELP,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", choices=("spread", "deception"), required=True, help="environment to train for")
    p.add_argument("--episodes", type=int, default=None,
                   help="training episodes (each of 25 steps, run B at a time); default: the env's tuned value")
    p.add_argument("--seed", type=int, default=0, help="seed of initialisation, exploration and initial states")
    p.add_argument("--out", required=True, help="output directory (team.pt, manifest.json, history.jsonl, best/)")
    p.add_argument("--max-minutes", type=float, default=None, help="stop after this much wall time, keep the best")
    p.add_argument("--worlds", type=int, default=None, help="worlds stepped together (B)")
    p.add_argument("--steps-per-update", type=float, default=None,
                   help="world-steps collected per MADDPG update (lower = more updates)")
    p.add_argument("--batch", type=int, default=None, help="replay rows per update")
    p.add_argument("--lr", type=float, default=None, help="Adam learning rate of actors and critics")
    p.add_argument("--eval-every", type=int, default=None, help="episodes between validation evaluations")
    p.add_argument("--init", metavar="TEAM_DIR", default=None,
                   help="fine-tune: start from this trained team's directory (e.g. generator/teams/deception)")
    p.add_argument("--execution", choices=("soft", "sampled"), default="soft",
                   help="how rollouts execute pi while training and validating: soft (the team's own vector, how "
                        "the shipped teams were trained; the default) or sampled (one-hot draws from pi)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="any other TrainConfig field, e.g. --set twin_critic=true --set gamma=0.9 (repeatable)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=run)
    return p


def _parse_value(text: str, like):
    if isinstance(like, bool):
        if text.lower() not in ("1", "0", "true", "false", "yes", "no"):
            raise ValueError(f"expected a boolean, got {text!r}")
        return text.lower() in ("1", "true", "yes")
    if isinstance(like, tuple):
        return tuple(float(x) for x in text.split(","))
    if isinstance(like, int):
        return int(text)
    if isinstance(like, float) or like is None:
        return float(text)
    return text


def build_config(args):
    """The TrainConfig that ``args`` ask for (env defaults, then explicit flags, then --set)."""
    from marlguard.generator.maddpg.train import TrainConfig

    kw = dict(ENV_DEFAULTS.get(args.env, {}))
    kw["env"] = args.env
    kw["seed"] = args.seed
    for flag, field in (("episodes", "episodes"), ("max_minutes", "max_minutes"), ("worlds", "n_worlds"),
                        ("steps_per_update", "transitions_per_update"), ("batch", "batch_size"),
                        ("eval_every", "eval_every")):
        v = getattr(args, flag, None)
        if v is not None:
            kw[field] = v
    if getattr(args, "lr", None) is not None:
        kw["lr_actor"] = kw["lr_critic"] = args.lr
    kw["init"] = getattr(args, "init", None)
    kw["execution"] = getattr(args, "execution", None) or "soft"
    if kw["execution"] == "sampled":  # the critic is trained on one-hot actions: it is shown one-hots
        kw["actor_relax"] = kw["target_relax"] = "gumbel_hard"
    base = TrainConfig(env=args.env)
    known = {f.name for f in fields(TrainConfig)}
    for item in args.set:
        key, sep, val = item.partition("=")
        if not sep or key not in known:
            raise UsageError(f"--set {item!r}: unknown TrainConfig field (known: {', '.join(sorted(known))})")
        try:
            kw[key] = _parse_value(val, getattr(base, key))
        except ValueError as e:
            raise UsageError(f"--set {item!r}: {e}") from None
    try:
        return TrainConfig(**kw)
    except ValueError as e:  # the config's own checks (an unknown env, a non-positive budget)
        raise UsageError(str(e)) from None


def run(args) -> int:
    from marlguard.generator.maddpg.train import train

    cfg = build_config(args)
    command = "marlguard " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv[1:] else None
    if command is None or "train" not in sys.argv[1:]:
        command = "marlguard train " + " ".join(
            f"--{k} {shlex.quote(str(v))}" for k, v in (("env", args.env), ("seed", args.seed), ("out", args.out),
                                                         ("init", args.init), ("execution", args.execution))
            if v is not None)
    manifest = train(cfg, args.out, progress=not args.quiet, command=command)
    if not args.quiet:
        print(f"team {manifest['sha256'][:16]} written to {args.out}; targets met: soft {manifest['targets_met']}, "
              f"sampled {manifest['targets_met_sampled']}")
    return 0
