"""Clean evaluation of a team on the numpy twin, by the shared metric definitions of ``marlguard.streams``.

Episode k runs from seed_k = ``seed_range(name).seed(start + k)`` (``team_evaluation`` for reported figures)
in the generator's one episode loop (``rollout.loop.run_batch``, no attack), so it starts where mpe2's
``reset(seed_k)`` would and any subset of episodes is reproducible on its own; all episodes run batched.
``execution`` says how they run: soft, ``act`` gives the executed actions (``team.act``); sampled, ``act``
gives pi(a|o) (``team.probs``; ``policy_of(team, execution)`` picks) and every agent executes a one-hot draw
from it (``rollout.execution``).

Metrics are per-step averages over the positions *after* each of the T steps (as the original MADDPG
benchmark, and so the paper's Table 1, computes them); the ``*_pre`` variants average the states *before*
each action instead (t = 0..T-1, what a dataset's step records hold). Per episode, then averaged:

- spread:    occupied_landmarks (and ``final_occupied`` at t = T), team_return = mean_i sum_t r_i,
             collisions = overlapping agent pairs per step
- deception: coop_dist, adversary_dist (squared distances to the target), team_return = sum_{i good} sum_t r_i,
             deceive_frac = fraction of episodes in which, at t = T, each landmark has a different good agent
             within 0.25 of it (``streams.metrics.landmarks_covered``); adv_over_coop = adversary_dist / coop_dist (ratio of the means)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from marlguard.generator.attacks.base import NoAttack
from marlguard.generator.rollout.execution import DEFAULT_EXECUTION, check_execution
from marlguard.generator.rollout.loop import RolloutConfig, run_batch
from marlguard.streams import metrics
from marlguard.streams.envspec import env_spec
from marlguard.streams.seeds import seed_range

DECEIVE_RADIUS = metrics.COVER_RADIUS
ActFn = Callable[[list], np.ndarray]


def episode_seeds(n: int, name: str = "team_evaluation", start: int = 0) -> list[int]:
    """The seeds of episodes start..start+n-1 of seed range ``name``."""
    r = seed_range(name)
    return [r.seed(start + k) for k in range(n)]


@dataclass
class ActingTeam:
    """A bare action function as the rollout's team: a clean run reads nothing but its output, which soft
    execution executes and sampled execution draws from."""

    act: ActFn
    env: str
    team_id: str = ""

    def policy(self, obs: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        a = self.act(obs)
        return a, a


def policy_of(team, execution: str = DEFAULT_EXECUTION) -> ActFn:
    """What ``evaluate`` is given for ``team`` under ``execution``: its executed actions (soft) or pi (sampled)."""
    return team.probs if check_execution(execution) == "sampled" else team.act


def rollout(act: ActFn, env: str, seeds, episode_len: int = 25,
            execution: str = DEFAULT_EXECUTION) -> dict[str, np.ndarray]:
    """Run one episode per seed, batched; returns positions (B, T+1, N, 2), landmarks (B, L, 2),
    target (B,), rewards (B, T, N) and actions (B, T, N, 5)."""
    seeds = np.asarray(seeds, dtype=np.int64)
    cfg = RolloutConfig(episodes=len(seeds), episode_len=episode_len, batch=len(seeds), run="evaluate",
                        execution=execution)
    batch = run_batch(ActingTeam(act, env), NoAttack(), cfg, np.arange(len(seeds), dtype=np.int64), seeds)
    return {"agent_pos": np.concatenate([batch.agent_pos, batch.final_agent_pos[:, None]], axis=1),
            "landmark_pos": batch.landmark_pos[:, 0], "target": batch.target, "rewards": batch.rewards,
            "actions": batch.actions}


def deceived(agent_pos_last: np.ndarray, landmark_pos: np.ndarray, good: tuple[int, ...],
             radius: float = DECEIVE_RADIUS) -> np.ndarray:
    """(B,) bool: some assignment of distinct good agents to landmarks puts each within ``radius``
    (``streams.metrics.landmarks_covered``, the shared definition)."""
    return metrics.landmarks_covered(agent_pos_last, landmark_pos, good, radius)


def episode_table(env: str, ro: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Per-episode metrics (arrays of length B) from a rollout."""
    spec = env_spec(env)
    p, lm, tgt = ro["agent_pos"], ro["landmark_pos"], ro["target"]
    t1 = p.shape[1]
    lm_t = np.broadcast_to(lm[:, None], (lm.shape[0], t1) + lm.shape[1:])
    returns = ro["rewards"].sum(axis=1)  # (B, N)
    out: dict[str, np.ndarray] = {}
    if spec.name == "spread":
        occ = metrics.occupied_landmarks(p, lm_t)  # (B, T+1)
        out["occupied_landmarks"] = occ[:, 1:].mean(1)
        out["occupied_landmarks_pre"] = occ[:, :-1].mean(1)
        out["final_occupied"] = occ[:, -1].astype(np.float64)
        out["team_return"] = returns.mean(axis=1)
        d = np.linalg.norm(p[:, 1:, :, None] - p[:, 1:, None, :], axis=-1)
        iu = np.triu_indices(p.shape[2], 1)
        out["collisions"] = (d[..., iu[0], iu[1]] < 0.3).sum(-1).mean(1)
    else:
        tt = np.broadcast_to(tgt[:, None], (len(tgt), t1))
        cd = metrics.coop_dist(p, lm_t, tt, spec)
        ad = metrics.adversary_dist(p, lm_t, tt, spec)
        out["coop_dist"], out["coop_dist_pre"] = cd[:, 1:].mean(1), cd[:, :-1].mean(1)
        out["adversary_dist"], out["adversary_dist_pre"] = ad[:, 1:].mean(1), ad[:, :-1].mean(1)
        out["deceived"] = deceived(p[:, -1], lm, spec.good_agents).astype(np.float64)
        out["team_return"] = returns[:, list(spec.good_agents)].sum(axis=1)
    return out


def summarise(env: str, table: dict[str, np.ndarray]) -> dict[str, float]:
    """Means over episodes (and the deception ratios)."""
    m = {k: float(np.mean(v)) for k, v in table.items()}
    if env == "deception":
        m["deceive_frac"] = m.pop("deceived")
        m["adv_over_coop"] = m["adversary_dist"] / max(m["coop_dist"], 1e-12)
    m["episodes"] = int(len(next(iter(table.values()))))
    return m


def evaluate(act: ActFn, env: str, n_episodes: int = 1000, seed_name: str = "team_evaluation",
             start: int = 0, episode_len: int = 25, execution: str = DEFAULT_EXECUTION) -> dict[str, float]:
    """Clean metrics of ``act`` over ``n_episodes`` episodes of seed range ``seed_name``."""
    return evaluate_on(act, env, episode_seeds(n_episodes, seed_name, start), episode_len, execution)


def evaluate_on(act: ActFn, env: str, seeds, episode_len: int = 25,
                execution: str = DEFAULT_EXECUTION) -> dict[str, float]:
    """Clean metrics of ``act`` over one episode per seed."""
    return summarise(env, episode_table(env, rollout(act, env, seeds, episode_len, execution)))


def random_policy(env: str, seed: int = 0) -> ActFn:
    """Uniform random actions in [0, 1]^5 (the baseline a trained team must beat)."""
    rng = np.random.default_rng(seed)
    n = env_spec(env).n_agents
    return lambda obs: rng.random((obs[0].shape[0], n, 5), dtype=np.float32)


def targets_met(env: str, m: dict[str, float]) -> dict[str, bool]:
    """Which of the team targets (the paper's clean figures; generator/RESULTS.md) the metrics ``m`` meet."""
    if env == "spread":
        return {"occupied>=1.611": m["occupied_landmarks"] >= 1.611, "stretch>=1.8": m["occupied_landmarks"] >= 1.8}
    return {"coop_dist<=0.163": m["coop_dist"] <= 0.163, "deceive_frac>=0.5": m["deceive_frac"] >= 0.5,
            "adv>=2coop": m["adv_over_coop"] >= 2.0}


def selection_score(env: str, m: dict[str, float]) -> float:
    """One number to keep the best checkpoint by: spread occupancy; deception the worst target ratio
    min(0.163 / coop_dist, deceive_frac / 0.5, adv_over_coop / 2) (>= 1 when all three are met)."""
    if env == "spread":
        return m["occupied_landmarks"]
    return min(0.163 / max(m["coop_dist"], 1e-9), m["deceive_frac"] / 0.5, m["adv_over_coop"] / 2.0)
