"""Generator benchmark: `generate` to Parquet vs a plain mpe2 loop with per-agent batch-1 policy calls, under
each execution mode; and the full sweep's wall time (``--only sweep``).

Both run the same shipped team on clean episodes in this process, in the same run and the same mode. The plain
loop is what one would write first: one mpe2 parallel env, and for every step one policy call per agent with a
batch of one observation (under sampled execution, the paper's ``np.random.choice(5, p=pi)`` made one-hot); it
keeps the rows in Python lists (no file), so its figure is generous to it.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np


def _plain_action(team, i: int, obs_i, rng) -> np.ndarray:
    """Soft (rng None): the team's executed vector; sampled: a one-hot draw from pi, as the paper's code."""
    if rng is None:
        return team.agent_act(i, obs_i)
    pi = team.agent_probs(i, obs_i)[0].astype(np.float64)
    return np.eye(5, dtype=np.float32)[rng.choice(5, p=pi / pi.sum())]


def plain_mpe2_loop(team, episodes: int, seed: int, execution: str = "sampled") -> float:
    """Steps/s of the naive loop: mpe2 parallel API, one batch-1 policy call per agent per step."""
    from marlguard.generator.envs.mpe import make_parallel_env

    env = make_parallel_env(team.env, 25, continuous=True)
    rng = np.random.default_rng(seed) if execution == "sampled" else None
    rows = []
    t0 = time.perf_counter()
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        while env.agents:
            actions = {name: _plain_action(team, i, obs[name], rng) for i, name in enumerate(team.spec.agents)}
            nxt, rewards, _, _, _ = env.step(actions)
            rows.append((obs, actions, rewards))
            obs = nxt
    elapsed = time.perf_counter() - t0
    env.close()
    return len(rows) / elapsed


def generate_to_parquet(team, episodes: int, seed: int, batch: int = 1024, execution: str = "sampled") -> float:
    """Steps/s of the `marlguard generate` path: twin rollouts written to a Parquet dataset."""
    from marlguard.generator.rollout.loop import RolloutConfig, rollout
    from marlguard.streams.datasets.dataset import DatasetWriter

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        with DatasetWriter(Path(tmp) / "bench.parquet", team.env, team.team_id, "demo") as writer:
            for b in rollout(team, None, RolloutConfig(episodes=episodes, seed=seed, batch=batch,
                                                                 execution=execution)):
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
    print(f"  {'env':10s} {'execution':9s} {'generate steps/s':>17s} {'plain mpe2 steps/s':>19s} {'speed-up':>9s}")
    for env in ("spread", "deception"):
        team = load_shipped(env)
        for mode in ("sampled", "soft"):
            fast = generate_to_parquet(team, n_gen, seed, execution=mode)
            slow = plain_mpe2_loop(team, n_plain, seed, execution=mode)
            print(f"  {env:10s} {mode:9s} {fast:17,.0f} {slow:19,.0f} {fast / slow:8.0f}x")


def run_sweep_bench(quick: bool = False) -> None:
    """The full sweep's wall time (both envs, every attack x setting x rate, 1000 episodes a cell, the default
    execution), beside the same sweep's clean cells alone (its floor: one cell's rollout cost x cells)."""
    from marlguard.tools.lab.sweep.run import SweepConfig, run_sweep

    episodes = 100 if quick else 1000
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        result = run_sweep(SweepConfig(out=Path(tmp) / "all", episodes=episodes), progress=False)
        full = time.perf_counter() - t0
        t0 = time.perf_counter()
        run_sweep(SweepConfig(out=Path(tmp) / "clean", episodes=episodes, attacks=("random",), settings=("white",),
                              rates=(0.0,)), progress=False)
        clean = time.perf_counter() - t0
    cells = sum(1 for r in result.rows if r["status"] == "ok")
    print(f"sweep: {cells} cells of {episodes} episodes, both envs, white and black (target < 180 s at 1000)")
    print(f"  full sweep {full:8.1f} s   clean cells only {clean:6.1f} s   ({full / max(cells, 1):.2f} s a cell)")
