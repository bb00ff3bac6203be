"""Generator benchmark: `generate` to Parquet vs a plain mpe2 loop with per-agent batch-1 policy calls.

Both run the same shipped team on clean episodes in this process, in the same run. The plain loop is what
one would write first: one mpe2 parallel env, and for every step one policy call per agent with a batch of
one observation; it keeps the rows in Python lists (no file), so its figure is generous to it.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path


def plain_mpe2_loop(team, episodes: int, seed: int) -> float:
    """Steps/s of the naive loop: mpe2 parallel API, one batch-1 policy call per agent per step."""
    from marlguard.generator.envs.mpe import make_parallel_env

    env = make_parallel_env(team.env, 25, continuous=True)
    rows = []
    t0 = time.perf_counter()
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        while env.agents:
            actions = {name: team.agent_act(i, obs[name]) for i, name in enumerate(team.spec.agents)}
            nxt, rewards, _, _, _ = env.step(actions)
            rows.append((obs, actions, rewards))
            obs = nxt
    elapsed = time.perf_counter() - t0
    env.close()
    return len(rows) / elapsed


def generate_to_parquet(team, episodes: int, seed: int, batch: int = 1024) -> float:
    """Steps/s of the `marlguard generate` path: twin rollouts written to a Parquet dataset."""
    from marlguard.generator.rollout.loop import RolloutConfig, rollout
    from marlguard.streams.datasets.dataset import DatasetWriter

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        with DatasetWriter(Path(tmp) / "bench.parquet", team.env, team.team_id, "demo") as writer:
            for b in rollout(team, None, RolloutConfig(episodes=episodes, seed=seed, batch=batch)):
                writer.add_columns(b.columns())
                for info in b.episode_infos():
                    writer.add_episode(info)
        elapsed = time.perf_counter() - t0
    return episodes * 25 / elapsed


def run_generator_bench(quick: bool = False) -> None:
    from marlguard.generator.maddpg.team import load_shipped
    from marlguard.streams.seeds import seed_range

    seed = seed_range("demo").start
    n_gen, n_plain = (2_000, 40) if quick else (10_000, 200)
    print(f"generator: clean episodes of the shipped teams ({n_gen} generated to Parquet; plain loop over {n_plain})")
    print(f"  {'env':10s} {'generate steps/s':>17s} {'plain mpe2 steps/s':>19s} {'speed-up':>9s}")
    for env in ("spread", "deception"):
        team = load_shipped(env)
        fast = generate_to_parquet(team, n_gen, seed)
        slow = plain_mpe2_loop(team, n_plain, seed)
        print(f"  {env:10s} {fast:17,.0f} {slow:19,.0f} {fast / slow:8.0f}x")
