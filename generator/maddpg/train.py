"""Training MADDPG teams on the numpy twin: ``TrainConfig`` and ``train(config, out_dir)``.

Loop (B worlds step together; all reset every ``episode_len`` steps):

    soft execution (``execution="soft"``, how the shipped teams were trained):
    y_t   = GumbelSoftmax(mu(o_t), explore_tau);  a_t = min(1, action_gain * y_t)   executed continuous action
    sampled execution (``execution="sampled"``, as ``rollout.execution`` runs a team):
    a_t   = e_K,  K ~ Categorical(softmax(mu(o_t)))  (= argmax(mu(o_t) + g), g ~ Gumbel)  executed one-hot,
            at the training temperature 1, which is the team's temperature: no sharpening anywhere
    o_t+1, r_t = twin.step(a_t);  at the episode's end every step becomes an n-step row
    (o_t, a_t, sum_{j<k} gamma^j r_t+j, o_t+k, gamma^k), k = min(n_step, T - t)       B rows per step
    after ``warmup_episodes``: one MADDPG update (maddpg_learner) per ``transitions_per_update`` rows, each
    sampled batch randomly rotated / reflected / landmark-relabelled when ``augment`` (maddpg_symmetry)
    every ``eval_every`` episodes: evaluate pi(a|o) = softmax(mu(o)/T) for each T in ``eval_temperatures`` on
    the ``team_training/validation`` seeds under the run's execution (sampled: T = 1 only), keep the best
    (team, T) by ``evaluate.selection_score``, checkpoint the latest and the best

The objective is MADDPG's either way (``learner``); under sampled execution the relaxations default to the
straight-through one-hot ("gumbel_hard", set by ``marlguard train --execution sampled``). ``init``: start from a
trained team (``finetune``: its actors, its critics where it saved them, a critic warm-up under frozen actors
where not); the init team is validated first, so the best checkpoint is never worse on validation than it.

At the end the best team is evaluated on 1000 episodes of the team_evaluation seed range under both execution
modes and written as ``out_dir/team.pt`` + ``out_dir/manifest.json`` (+ ``critics.pt``); ``history.jsonl``
holds every periodic evaluation.
Progress goes to a ``marlguard.streams.progress`` bar, the periodic evaluations to this module's logger.
"""

from __future__ import annotations

import copy
import json
import logging
import shutil
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import torch

from marlguard.generator.envs.twin import Twin
from marlguard.generator.maddpg.finetune import CRITICS_FILE, init_learner, save_critics
from marlguard.generator.maddpg.gumbel import gumbel_softmax_np
from marlguard.generator.maddpg.learner import LearnerConfig, Maddpg
from marlguard.generator.maddpg.replay import ReplayBuffer
from marlguard.generator.maddpg.symmetry import Symmetry
from marlguard.generator.maddpg.team import Team
from marlguard.generator.rollout import evaluate as ev
from marlguard.streams.artifacts import atomic_path
from marlguard.streams.envspec import env_spec
from marlguard.streams.progress import Progress, as_progress
from marlguard.streams.seeds import seed_range

logger = logging.getLogger(__name__)


@dataclass
class TrainConfig:
    """Everything a training run depends on; the defaults are the measured best for ``spread``."""

    env: str = "spread"  # 'spread' or 'deception'
    episodes: int = 180_000  # world-episodes to train for (B per round)
    seed: int = 0  # torch init, exploration noise, replay sampling and the twin's initial states
    max_minutes: float | None = None  # stop early after this much wall time (the best so far is kept)
    n_worlds: int = 64  # B worlds stepped together
    episode_len: int = 25
    batch_size: int = 256  # rows per update (each row updates every member of a shared group; Lowe et al.: 1024)
    buffer_size: int = 1_000_000
    transitions_per_update: float = 16.0  # world-steps collected per MADDPG update (Lowe et al.: 100)
    warmup_episodes: int = 1024  # episodes collected before the first update
    share: bool = True  # same-role agents share one actor and one critic
    agent_id: bool = False  # one-hot agent id appended to a shared actor's input
    explore_tau: float = 1.0  # Gumbel-softmax temperature of the exploration samples
    action_gain: float = 1.0  # executed action min(1, gain * pi); 1 = "soft" (pi itself), 2 = full diagonal force
    lr_actor: float = 1e-2
    lr_critic: float = 1e-2
    lr_final_frac: float = 0.3  # learning rates decay linearly to this fraction at the last episode
    gamma: float = 0.95
    n_step: int = 5  # n-step TD targets (1 = Lowe et al.)
    augment: bool = True  # replay rows randomly rotated / reflected / landmark-relabelled (maddpg_symmetry)
    tau: float = 0.01
    hidden: int = 64
    grad_clip: float = 0.5
    actor_reg: float = 1e-3
    reward_scale: float = 1.0
    twin_critic: bool = True  # TD3 clipped double Q (Lowe et al.: one critic)
    policy_delay: int = 2  # TD3 delayed actor updates (Lowe et al.: 1)
    actor_relax: str = "gumbel"
    target_relax: str = "gumbel"
    eval_every: int = 8192  # episodes between validation evaluations / checkpoints
    eval_episodes: int = 400
    eval_temperatures: tuple[float, ...] = (1.0, 0.5, 0.25)
    final_eval_episodes: int = 1000
    threads: int = 1  # torch threads (one measured fastest here)
    execution: str = "soft"  # how rollouts execute pi while training and validating: "soft" or "sampled"
    init: str | None = None  # a trained team's directory to start from (fine-tuning); None: from scratch
    critic_warmup_updates: int = 4000  # with ``init`` and no saved critics: critic-only updates first
    validate_init: bool = True  # with ``init``: the init team is the first candidate for the best checkpoint

    def learner_config(self) -> LearnerConfig:
        names = {f.name for f in fields(LearnerConfig)}
        return LearnerConfig(**{k: v for k, v in asdict(self).items() if k in names})

    def __post_init__(self):
        env_spec(self.env)
        if self.execution not in ("soft", "sampled"):
            raise ValueError(f"unknown execution {self.execution!r}; known: soft, sampled")
        # sampled: validated at the training temperature only (no sharpening at execution)
        temps = (1.0,) if self.execution == "sampled" else self.eval_temperatures
        self.eval_temperatures = tuple(float(t) for t in temps)
        if self.init is not None:
            self.init = str(self.init)
        if self.episodes < 1 or self.n_worlds < 1 or self.transitions_per_update <= 0:
            raise ValueError("episodes, n_worlds and transitions_per_update must be positive")


def team_of(learner: Maddpg, env: str, temperature: float) -> Team:
    """A Team holding copies of the learner's current actors."""
    return Team(env, [(g.members, copy.deepcopy(g.actor)) for g in learner.groups], temperature,
                action_gain=learner.cfg.action_gain)


def _update_due(learner: Maddpg, buf: ReplayBuffer, cfg: TrainConfig, steps: int, rng, aug=None) -> None:
    """Run the updates owed after ``steps`` world-steps (one per ``transitions_per_update``)."""
    for _ in range(int(steps / cfg.transitions_per_update) - learner.n_updates):
        batch = buf.sample(cfg.batch_size, rng)
        learner.update(*(aug(*batch, rng) if aug is not None else batch))


def _add_n_step(buf: ReplayBuffer, obs, act, rew, n: int, gamma: float) -> None:
    """Store one finished episode (obs[0..T], act/rew[0..T-1]) as n-step rows:
    r = sum_{j<k} gamma^j r_{t+j}, o' = o_{t+k}, d = gamma^k, k = min(n, T - t)."""
    t_len = len(act)
    for t in range(t_len):
        k = min(n, t_len - t)
        ret = sum(gamma ** j * rew[t + j] for j in range(k))
        buf.add(obs[t], act[t], ret, obs[t + k], gamma ** k)


def _validate(learner: Maddpg, cfg: TrainConfig, seeds) -> tuple[float, float, dict]:
    """(best score, its temperature, its metrics) over the evaluation temperatures."""
    best = (-np.inf, 1.0, {})
    for temp in cfg.eval_temperatures:
        team = team_of(learner, cfg.env, temp)
        m = ev.evaluate_on(ev.policy_of(team, cfg.execution), cfg.env, seeds, cfg.episode_len,
                           execution=cfg.execution)
        s = ev.selection_score(cfg.env, m)
        if s > best[0]:
            best = (s, temp, m)
    return best


def _explore(z: np.ndarray, rng: np.random.Generator, cfg: TrainConfig) -> np.ndarray:
    """The executed exploration actions of logits z (B, N, 5): soft min(1, k GumbelSoftmax(z, tau)); sampled
    the one-hot e_K, K = argmax(z + g) ~ softmax(z)."""
    if cfg.execution == "sampled":
        k = gumbel_softmax_np(z, rng, 1.0).argmax(-1)  # the argmax of softmax(z + g) is that of z + g
        return (k[..., None] == np.arange(z.shape[-1])).astype(np.float32)
    return np.minimum(1.0, cfg.action_gain * gumbel_softmax_np(z, rng, cfg.explore_tau)).astype(np.float32)


def _play_episode(twin: Twin, learner: Maddpg, buf: ReplayBuffer, cfg: TrainConfig, rngs, steps: int,
                  aug=None) -> int:
    """One episode of every world with exploration, stored and learnt from; returns the world-steps so far.
    ``rngs`` = (resets, exploration, replay sampling)."""
    reset_rng, act_rng, sample_rng = rngs
    warm_steps = cfg.warmup_episodes * cfg.episode_len
    jo = np.concatenate(twin.reset(reset_rng), axis=1)
    ep_obs, ep_act, ep_rew = [jo], [], []
    for _ in range(cfg.episode_len):
        a = _explore(learner.logits(torch.from_numpy(jo)).numpy(), act_rng, cfg)
        obs2, r = twin.step(a)
        jo = np.concatenate(obs2, axis=1)
        ep_obs.append(jo), ep_act.append(a), ep_rew.append(r)
        if cfg.n_step == 1:
            buf.add(ep_obs[-2], a, r, jo, cfg.gamma)
        steps += cfg.n_worlds
        if steps > warm_steps and cfg.n_step == 1:
            _update_due(learner, buf, cfg, steps - warm_steps, sample_rng, aug)
    if cfg.n_step > 1:
        _add_n_step(buf, ep_obs, ep_act, ep_rew, cfg.n_step, cfg.gamma)
        if steps > warm_steps:
            _update_due(learner, buf, cfg, steps - warm_steps, sample_rng, aug)
    return steps


def _main_targets_met(env: str, m: dict) -> bool:
    """spread: the occupancy target; deception: every target."""
    met = list(ev.targets_met(env, m).values())
    return met[0] and (env == "spread" or all(met))


def _checkpoint(learner: Maddpg, cfg: TrainConfig, out: Path, episodes: int, wall: float, val_seeds, best: dict,
                hist_f, say) -> tuple[dict, dict]:
    """Validates the current actors, appends to history.jsonl, writes last.pt and (if better) best/;
    returns (the best so far, these metrics)."""
    score, temp, m = _validate(learner, cfg, val_seeds)
    hist_f.write(json.dumps({**m, "eval_episodes": m["episodes"], "episodes": episodes, "updates": learner.n_updates,
                             "wall_s": round(wall, 1), "temperature": temp, "score": score}) + "\n")
    hist_f.flush()
    team = team_of(learner, cfg.env, temp)
    with atomic_path(out / "last.pt") as tmp:
        torch.save(team.payload(), tmp)
    if score > best["score"]:
        best = {"score": score, "temperature": temp, "episodes": episodes, "wall_s": wall,
                "updates": learner.n_updates, "metrics": m}
        critics = save_critics(learner, out / "best")
        team.save(out / "best", {"validation": m, "episodes": episodes, "critics_sha256": critics})
    key = "occupied_landmarks" if cfg.env == "spread" else "coop_dist"
    extra = "" if cfg.env == "spread" else f" deceive {m['deceive_frac']:.2f} adv/coop {m['adv_over_coop']:.2f}"
    say(f"[{wall:7.1f}s] ep {episodes:8d} upd {learner.n_updates:7d} T={temp:g} {key} {m[key]:.3f}{extra} "
        f"return {m['team_return']:.2f} score {score:.3f} (best {best['score']:.3f})")
    return best, m


def train(config: TrainConfig, out_dir: str | Path, progress: Progress | bool | None = True,
          command: str | None = None) -> dict:
    """Train a team by ``config``; write out_dir/{team.pt, manifest.json, history.jsonl, best/, last.pt}.

    Returns the manifest. Stops after ``config.episodes`` episodes or ``config.max_minutes``. ``progress``:
    where episodes are reported (True or None: a ``progress_bar``; False: nowhere, and the periodic
    evaluations are logged at DEBUG instead of INFO).
    """
    cfg = config
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    spec = env_spec(cfg.env)
    rngs = (np.random.default_rng(seed_range("team_training/training").seed(cfg.seed)),
            np.random.default_rng([cfg.seed, 1]), np.random.default_rng([cfg.seed, 2]))
    val_seeds = seed_range("team_training/validation").seeds(cfg.eval_episodes)
    twin = Twin(cfg.env, n_worlds=cfg.n_worlds, episode_len=cfg.episode_len, continuous=True)
    say = logger.debug if progress is False else logger.info
    learner, init = _learner(cfg, say)
    buf = ReplayBuffer(cfg.buffer_size, sum(spec.obs_sizes), spec.n_agents)
    aug = Symmetry(cfg.env, spec.obs_sizes) if cfg.augment else None
    bar, own_bar = as_progress(progress, cfg.episodes, f"train {cfg.env}", "ep")
    hist_f = open(out / "history.jsonl", "w")  # noqa: SIM115 - closed in the finally below
    t0 = time.perf_counter()
    episodes = steps = 0
    next_eval = cfg.eval_every
    best = {"score": -np.inf}
    first_target_s = None
    say(f"training {cfg.env}: {cfg.episodes} episodes in {cfg.n_worlds} worlds, seed {cfg.seed}, "
        f"groups {[g.members for g in learner.groups]}, 1 update / {cfg.transitions_per_update:g} steps, "
        f"{cfg.execution} execution")
    try:
        if init and cfg.validate_init:  # the init team itself is the first candidate
            best, _ = _checkpoint(learner, cfg, out, 0, 0.0, val_seeds, best, hist_f, say)
        while episodes < cfg.episodes:
            if cfg.max_minutes is not None and time.perf_counter() - t0 > 60 * cfg.max_minutes:
                say(f"time limit of {cfg.max_minutes} min reached")
                if episodes > next_eval - cfg.eval_every:  # the actors since the last evaluation are candidates too
                    best, _ = _checkpoint(learner, cfg, out, episodes, time.perf_counter() - t0, val_seeds, best,
                                          hist_f, say)
                break
            steps = _play_episode(twin, learner, buf, cfg, rngs, steps, aug)
            episodes += cfg.n_worlds
            frac = 1.0 - (1.0 - cfg.lr_final_frac) * min(1.0, episodes / cfg.episodes)
            learner.set_lr(cfg.lr_actor * frac, cfg.lr_critic * frac)
            bar.set_postfix_str(f"upd {learner.n_updates} best {best['score']:.3f}", refresh=False)
            bar.update(cfg.n_worlds)
            if episodes >= next_eval or episodes >= cfg.episodes:
                next_eval += cfg.eval_every
                wall = time.perf_counter() - t0
                best, m = _checkpoint(learner, cfg, out, episodes, wall, val_seeds, best, hist_f, say)
                if first_target_s is None and _main_targets_met(cfg.env, m):
                    first_target_s = wall  # validation first met the (main) targets
    finally:
        hist_f.close()
        if own_bar:
            bar.close()
    wall = time.perf_counter() - t0
    return _finish(cfg, out, command, best, episodes, learner.n_updates, wall, first_target_s, init, say)


def _learner(cfg: TrainConfig, say) -> tuple[Maddpg, dict]:
    """The learner, started from ``cfg.init`` when given (``finetune``); what the manifest records of it."""
    spec = env_spec(cfg.env)
    learner = Maddpg(spec.obs_sizes, spec.roles, cfg.share, cfg.learner_config())
    if cfg.init is None:
        return learner, {}
    init = init_learner(learner, cfg.init, cfg.env, cfg.action_gain)
    if init["critics"] == "warm-up":
        learner.actors_frozen_until = cfg.critic_warmup_updates
        init["critic_warmup_updates"] = cfg.critic_warmup_updates
        say(f"init team {init['init_team_id'][:12]} saved no critics: {cfg.critic_warmup_updates} critic-only "
            "updates under its frozen actors first")
    else:
        say(f"init team {init['init_team_id'][:12]}: actors and critics loaded")
    return learner, init


def _final_metrics(team: Team, cfg: TrainConfig) -> dict:
    """The best team on the team_evaluation seeds: soft (``metrics``, as every team records) and sampled."""
    soft = ev.evaluate(team.act, cfg.env, cfg.final_eval_episodes, "team_evaluation", execution="soft")
    sampled = ev.evaluate(team.probs, cfg.env, cfg.final_eval_episodes, "team_evaluation", execution="sampled")
    return {"metrics": soft, "metrics_seed_range": "team_evaluation",
            "metrics_first50": ev.evaluate(team.act, cfg.env, 50, "team_evaluation", execution="soft"),
            "targets_met": ev.targets_met(cfg.env, soft), "metrics_sampled": sampled,
            "targets_met_sampled": ev.targets_met(cfg.env, sampled)}


def _finish(cfg: TrainConfig, out: Path, command: str | None, best: dict, episodes: int, updates: int,
            wall: float, first_target_s: float | None, init: dict, say) -> dict:
    """Evaluates the best checkpoint on the team_evaluation seeds and writes it as out/team.pt + manifest
    (+ its critics.pt)."""
    from marlguard.generator.maddpg.team import load_team
    team = load_team(out / "best")
    shutil.copyfile(out / "best" / CRITICS_FILE, out / CRITICS_FILE)
    final = _final_metrics(team, cfg)
    manifest = {
        "env": cfg.env, "command": command, "seed": cfg.seed, "episodes": best["episodes"],
        "episodes_run": episodes, "updates": best["updates"], "updates_run": updates,
        "wall_time_s": round(best["wall_s"], 1), "wall_time_run_s": round(wall, 1),
        "first_target_wall_s": None if first_target_s is None else round(first_target_s, 1),
        **final, "validation": best["metrics"], "validation_execution": cfg.execution,
        "trained_execution": cfg.execution, **init, "critics_sha256": team.manifest["critics_sha256"],
        "config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(cfg).items()},
        "torch": torch.__version__,
    }
    team.save(out, manifest)
    say(f"done in {wall:.0f}s: best at episode {best['episodes']} (T={best['temperature']:g}); "
        f"clean metrics over {cfg.final_eval_episodes} evaluation episodes: "
        + "; ".join(f"{mode}: " + ", ".join(f"{k} {v:.4g}" for k, v in final[key].items())
                    for mode, key in (("soft", "metrics"), ("sampled", "metrics_sampled"))))
    return team.manifest
