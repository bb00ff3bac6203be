"""Synthetic episodes: random but valid records of every kind, to exercise the wire without a team.

Not a simulation: agents drift randomly around landmarks. They stand in for the generator wherever only the
transport is under test (`marlguard synth`, transport tests, the streams benchmark, the soak). Their begins say
the execution mode (default: the generator's, so a detector with its default model set takes them); under
sampled execution each action is the one-hot e_K, K ~ Categorical(p), of the random soft vector p that soft
execution would send, drawn from a stream of its own so the rest of the episode is the same in both modes.
"""

from __future__ import annotations

import time

import numpy as np

from marlguard.generator.rollout.execution import DEFAULT_EXECUTION, check_execution
from marlguard.streams import metrics
from marlguard.streams.envspec import ACTION_DIM, env_spec
from marlguard.streams.records import Begin, End, Step, Truth
from marlguard.streams.transport.publish import RecordPublisher

SYNTH_TEAM = "0" * 64  # no trained team behind synthetic episodes


def synthetic_episode(env: str, run: str, episode: int, seed: int, steps: int = 25, n_shards: int = 1,
                      attacked: bool = False, execution: str = DEFAULT_EXECUTION):
    """begin, (step, truth) x steps, end of one synthetic episode; deterministic in ``seed``."""
    spec = env_spec(env)
    rng = np.random.default_rng(seed)
    draws = np.random.default_rng([seed, 1]) if check_execution(execution) == "sampled" else None
    n, n_lm = spec.n_agents, spec.n_landmarks
    landmarks = rng.uniform(-1, 1, (n_lm, 2))
    pos = rng.uniform(-1, 1, (n, 2))
    target = int(rng.integers(n_lm)) if spec.has_target else -1
    begin = Begin(run, episode, env, spec.agents, spec.roles, spec.obs_sizes, SYNTH_TEAM, seed, n_shards, steps,
                  execution)
    pairs, rewards, positions, overridden = [], [], [], []
    for t in range(steps):
        obs = tuple(rng.normal(size=k).astype(np.float32) for k in spec.obs_sizes)
        logits = rng.normal(size=(n, ACTION_DIM))
        actions = (np.exp(logits) / np.exp(logits).sum(-1, keepdims=True)).astype(np.float32)
        if draws is not None:
            actions = _one_hot_draws(actions, draws)
        r = -np.linalg.norm(pos[:, None] - landmarks[None], axis=-1).min(-1)
        step = Step(run, episode, t, env, obs, actions, r, pos.copy(), landmarks, target)
        hit = attacked and bool(rng.random() < 0.5)
        truth = Truth(run, episode, t, hit, 0 if attacked else -1, "synthetic" if attacked else "none",
                      "white" if attacked else "none", 0.5 if attacked else 0.0)
        pairs.append((step, truth))
        rewards.append(r)
        positions.append(pos.copy())
        overridden.append(hit)
        pos = np.clip(pos + rng.normal(scale=0.05, size=pos.shape), -1.5, 1.5)
    agent_returns = np.sum(rewards, axis=0)
    tgt = np.full(steps, target) if spec.has_target else None
    lms = np.broadcast_to(landmarks, (steps, n_lm, 2))
    after = metrics.states_after(np.array(positions), pos)
    end = End(run, episode, env, steps, metrics.team_return(spec, agent_returns),
              tuple(float(x) for x in agent_returns), metrics.episode_metrics(env, after, lms, tgt),
              metrics.attack_rate(overridden), pos, landmarks)
    return begin, pairs, end


def _one_hot_draws(probs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """e_K per row, K ~ Categorical(probs[i]) (inverse CDF of one uniform per row)."""
    cdf = np.cumsum(probs, axis=-1)
    k = np.minimum((cdf < rng.random((len(probs), 1)) * cdf[:, -1:]).sum(-1), probs.shape[-1] - 1)
    return np.eye(probs.shape[-1], dtype=np.float32)[k]


def publish_episodes(pub: RecordPublisher, env: str, run: str, episodes: int, steps: int, seed: int,
                     rate_hz: float = 0.0, first_episode: int = 0, execution: str = DEFAULT_EXECUTION) -> int:
    """Publishes ``episodes`` synthetic episodes of ``execution`` mode; ``rate_hz`` > 0 paces steps. Returns
    records sent."""
    period = 1.0 / rate_hz if rate_hz > 0 else 0.0
    next_at = time.perf_counter()
    for e in range(first_episode, first_episode + episodes):
        begin, pairs, end = synthetic_episode(env, run, e, seed + e, steps, pub.n_shards, attacked=e % 2 == 1,
                                              execution=execution)
        pub.publish(begin)
        for step, truth in pairs:
            pub.publish(step)
            pub.publish(truth)
            if period:
                next_at += period
                time.sleep(max(0.0, next_at - time.perf_counter()))
        pub.publish(end)
    return pub.sent
