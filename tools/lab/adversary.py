"""Training the compromised agent's adversarial policy, and measuring the damage it really does.

The policy is trained by generator/adversary (PPO, teammates frozen; white-box on the true reward, black-box
imagined in the attacker's learned models with a surrogate objective). Afterwards its true damage is measured
here, where the true team is at hand: the paired reward drop

    drop % = (R_clean - R_attack) / |R_clean| x 100

on held-out ``adversary_training`` seeds (start + 500,000 on), at rates 0.25, 0.5 and 1, beside the
least-preferred randomly-timed attack on the same episodes. For a black-box policy that is our measurement,
not the attacker's. The policy, its manifest entry (command, seed, config, wall time, the training curve's
ends, team id, sha256) and the damage are written to the output folder; other entries there are kept.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from marlguard.generator.adversary.config import PPOConfig
from marlguard.generator.rollout.execution import DEFAULT_EXECUTION
from marlguard.streams.errors import MarlguardError, UsageError

DAMAGE_RATES = (0.25, 0.5, 1.0)


@dataclass
class AdversaryJob:
    """One policy to train. ``team`` None: the shipped team of ``env``; ``compromised`` None: the default agent;
    ``blackbox`` None: the shipped black-box models (setting black); ``eval_episodes`` held-out episodes per
    rate for the damage measured afterwards (0: skip); ``command`` what the manifest records as its maker;
    ``execution`` how the team executes in training and in the damage runs (recorded with the policy)."""

    env: str
    setting: str
    out: str | Path
    team: str | None = None
    compromised: int | None = None
    blackbox: str | None = None
    ppo: PPOConfig = field(default_factory=PPOConfig)
    eval_episodes: int = 1000
    command: str = ""
    execution: str = DEFAULT_EXECUTION


@dataclass
class TrainedAdversary:
    """The trained policy's agent, the team it was trained against, and its manifest entry (with ``damage``
    when measured)."""

    agent: int
    team_id: str
    manifest: dict


def train_adversary(job: AdversaryJob, progress: bool = True) -> TrainedAdversary:
    """Trains, checkpoints every 25 iterations, measures the damage, saves. Iterations report to a
    ``progress_bar`` (``progress`` False: nowhere). UsageError: a budget below 1, no such team, black-box models that do not fit."""
    from marlguard.generator.adversary import save, train

    team, models = _ground(job)
    t0 = time.perf_counter()

    def entry(history: list[dict]) -> dict:
        return manifest_entry(job, models, history, time.perf_counter() - t0)

    def checkpoint(net, history):
        save(net, job.out, team.env, job.setting, team.team_id, entry(history), job.execution)

    net, history = train(team, job.setting, job.compromised, job.ppo, models, progress, checkpoint,
                         execution=job.execution)
    man = entry(history)
    if job.eval_episodes > 0:
        man["damage"] = measured_damage(team, job.setting, job.eval_episodes, job.compromised, models, job.out,
                                        job.execution)
    save(net, job.out, team.env, job.setting, team.team_id, man, job.execution)
    return TrainedAdversary(net.m, team.team_id, man)


def _ground(job: AdversaryJob):
    """(the team, the attacker's black-box models or None for white-box)."""
    from marlguard.generator.blackbox import load_for_team
    from marlguard.generator.maddpg.team import load_shipped, load_team
    from marlguard.generator.rollout.execution import check_execution

    try:
        if min(job.ppo.iterations, job.ppo.worlds) < 1:
            raise UsageError("--iterations and --worlds must be at least 1")
        check_execution(job.execution)
        team = load_team(job.team, env=job.env) if job.team else load_shipped(job.env)
        models = load_for_team(team, job.blackbox, job.compromised, job.execution) if job.setting == "black" else None
    except MarlguardError:
        raise
    except ValueError as err:
        raise UsageError(str(err)) from None
    return team, models


def manifest_entry(job: AdversaryJob, models, history: list[dict], seconds: float) -> dict:
    """The policy's manifest entry: how it was made and the ends of its training curve."""
    ends = [h["episode_reward"] for h in history]
    cfg = job.ppo
    return {"command": job.command, "seed": cfg.seed, "config": cfg.as_dict(), "iterations_run": len(history),
            "blackbox_sha256": models.manifest.get("sha256") if models is not None else None,
            "wall_time_s": round(seconds, 1),
            "objective": _objective(job.setting, cfg.objective),
            "objective_first10": sum(ends[:10]) / len(ends[:10]), "objective_last10": sum(ends[-10:]) / len(ends[-10:])}


def _objective(setting: str, objective: str) -> str:
    if setting == "white":
        return "true team reward"
    if objective == "own-reward":
        return "own reward: played in the real environment as the compromised agent, replica ranking"
    return f"surrogate: {objective}"


def measured_damage(team, setting: str, episodes: int, compromised: int | None, models,
                    policy_dir: str | Path, execution: str = DEFAULT_EXECUTION) -> list[dict]:
    """The true damage of the policy in ``policy_dir`` on held-out seeds, beside the randomly-timed attack's,
    at DAMAGE_RATES: one row per rate."""
    from marlguard.generator.attacks import attack_options
    from marlguard.generator.rollout.effect import effects
    from marlguard.streams.seeds import seed_range

    cells = [(a, setting, r) for a in ("random", "adversarial") for r in DAMAGE_RATES]
    rows = effects(team, cells, episodes, seed_range("adversary_training/damage").take(episodes).start,
                   replica=models, compromised=compromised, options=attack_options(str(policy_dir)),
                   execution=execution)
    by = {(c.attack, c.rate): c for c in rows}
    return [{"rate": r, "adversarial_drop_pct": round(by["adversarial", r].drop_pct, 2),
             "adversarial_ci": round(by["adversarial", r].drop_ci, 2),
             "random_drop_pct": round(by["random", r].drop_pct, 2)} for r in DAMAGE_RATES]
