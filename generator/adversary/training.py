"""Training an adversarial policy for one team, compromised agent and setting.

White-box: PPO on the true world with the true reward (``WhiteBoxGround``). Black-box: PPO on episodes
imagined in the attacker's learned models with the surrogate objective (``ImaginedGround``); its starts are
first observations of reconnaissance episodes, and nothing but observations and actions is used. Black-box
with the objective "own-reward": PPO in the real environment played as agent m, on agent m's own reward and
the replica's ranking (``InteractiveGround``: what the attacker sees, nothing of the team's policy).
White-box initial states are drawn by a generator seeded with the ``adversary_training/training`` start and
the config seed (never an evaluation or sweep seed); black-box starts are first observations of
reconnaissance episodes of their own slice, ``reconnaissance/adversary_starts`` (after the ones the
shipped black-box models were fitted and held out on). Iterations are reported to a
``marlguard.streams.progress`` bar.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import torch

from marlguard.generator.adversary.imagined_ground import ImaginedGround
from marlguard.generator.adversary.policy import AdversaryNet
from marlguard.generator.adversary.ppo import PPOConfig, collect, update
from marlguard.generator.adversary.white_ground import WhiteBoxGround
from marlguard.generator.attacks.base import default_compromised
from marlguard.generator.rollout.execution import DEFAULT_EXECUTION
from marlguard.streams.progress import Progress, as_progress
from marlguard.streams.seeds import seed_range

RECON_STARTS = 4000  # reconnaissance episodes whose first observations start imagined episodes


def make_ground(team, setting: str, m: int, episode_len: int, models=None, objective: str = "kl",
                execution: str = DEFAULT_EXECUTION):
    """The training ground of ``setting`` ("white" or "black"; black needs the attacker's ``models``), the
    team executing as ``execution`` says."""
    if setting == "white":
        return WhiteBoxGround(team, m, episode_len, execution)
    if setting != "black":
        raise ValueError(f"unknown setting {setting!r}; known: white, black")
    if models is None:
        raise ValueError("a black-box adversarial policy needs the attacker's black-box models")
    if objective == "own-reward":
        from marlguard.generator.adversary.interactive_ground import InteractiveGround

        return InteractiveGround(team, models, m, episode_len, execution)
    from marlguard.generator.blackbox.recon import collect as recon

    data = recon(team, RECON_STARTS, episode_len=episode_len, progress=False, seeds="reconnaissance/adversary_starts",
                 execution=execution)
    return ImaginedGround(models, [o[:, 0] for o in data.obs], m, episode_len, objective, execution)


def train(team, setting: str = "white", compromised: int | None = None, cfg: PPOConfig | None = None,
          models=None, progress: Progress | bool | None = None,
          checkpoint: Callable[[AdversaryNet, list[dict]], None] | None = None,
          checkpoint_every: int = 25, execution: str = DEFAULT_EXECUTION) -> tuple[AdversaryNet, list[dict]]:
    """(the trained net, one dict of figures per iteration), trained with the team executing as ``execution``
    says. Each iteration is reported to ``progress``
    (None: a ``progress_bar``; False: nowhere) with its objective; ``checkpoint(net, history)`` every
    ``checkpoint_every`` iterations and at the end."""
    cfg = cfg or PPOConfig()
    m = default_compromised(team.spec) if compromised is None else int(compromised)
    if not 0 <= m < team.spec.n_agents:
        raise ValueError(f"compromised agent {m} is not one of 0..{team.spec.n_agents - 1}")
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng([seed_range("adversary_training/training").start, cfg.seed])
    ground = make_ground(team, setting, m, cfg.episode_len, models, cfg.objective, execution)
    net = AdversaryNet(ground.obs_sizes, m)
    net.fit_normaliser(_warmup_obs(ground, cfg, rng))
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    history: list[dict] = []
    bar, own_bar = as_progress(progress, cfg.iterations, f"adversary {team.env} {setting}", "it")
    try:
        for i in range(cfg.iterations):
            t0 = time.perf_counter()
            batch = collect(ground, net, cfg, rng)
            figures = {"iteration": i, "episode_reward": batch.episode_reward,
                       "fired": float(batch.fired.float().mean()), **update(net, opt, batch, cfg, rng),
                       "seconds": time.perf_counter() - t0}
            history.append(figures)
            bar.set_postfix_str(f"objective {figures['episode_reward']:.3f}", refresh=False)
            bar.update(1)
            if checkpoint and ((i + 1) % checkpoint_every == 0 or i + 1 == cfg.iterations):
                checkpoint(net, history)
    finally:
        if own_bar:
            bar.close()
    return net, history


def _warmup_obs(ground, cfg: PPOConfig, rng: np.random.Generator) -> np.ndarray:
    """Joint observations of one clean pass (no override fires), to fit the input normalisation."""
    n = min(cfg.worlds, 256)
    ground.reset(n, rng)
    seen = []
    for _ in range(cfg.episode_len):
        obs, _, executed_m = ground.view()
        seen.append(np.concatenate(obs, axis=1))
        ground.step(executed_m, np.zeros(n, bool))
    return np.concatenate(seen)

