"""The numpy twin equals mpe2: same starts, same actions -> same positions, observations, rewards.

Each case runs W worlds through mpe2 one by one (via the adapter) and through one Twin of B = W worlds at
once, over whole episodes, and compares every step to 1e-9 (they are in fact bit-identical). Crowded
starts put agents inside each other's radius so that contact forces and collision penalties are exercised.
"""

from __future__ import annotations

import numpy as np
import pytest

from marlguard.generator.envs.mpe import MpeEnv, executed_actions, mpe2_initial_state
from marlguard.generator.envs.twin import Twin
from marlguard.streams.envspec import env_spec

TOL = 1e-9
ENVS = ["spread", "deception"]
FORMATS = [pytest.param(True, id="continuous"), pytest.param(False, id="discrete")]


def starts(env: str, rng: np.random.Generator, w: int, crowded: bool):
    """W initial states (pos, vel, landmarks, target); crowded ones pack agents within ~0.25 of each other."""
    spec = env_spec(env)
    n, m = spec.n_agents, spec.n_landmarks
    if crowded:
        centre = rng.uniform(-0.5, 0.5, (w, 1, 2))
        pos = centre + rng.uniform(-0.12, 0.12, (w, n, 2))
    else:
        pos = rng.uniform(-1, 1, (w, n, 2))
    vel = rng.uniform(-0.3, 0.3, (w, n, 2)) if crowded else np.zeros((w, n, 2))
    lm = rng.uniform(-1, 1, (w, m, 2))
    target = rng.integers(m, size=w) if spec.has_target else np.full(w, -1)
    return pos, vel, lm, target


def action_sequence(rng: np.random.Generator, w: int, t: int, n: int, continuous: bool) -> np.ndarray:
    """Actions (T, W, N[, 5]): a mix of uniform, soft-max-like, one-hot and slightly out-of-range vectors."""
    if not continuous:
        return rng.integers(0, 5, (t, w, n))
    a = rng.random((t, w, n, 5))
    soft = np.exp(3 * rng.normal(size=a.shape))
    soft /= soft.sum(-1, keepdims=True)
    onehot = np.eye(5)[rng.integers(0, 5, a.shape[:-1])]
    pick = rng.integers(0, 4, a.shape[:-1] + (1,))
    a = np.where(pick == 0, a, np.where(pick == 1, soft, np.where(pick == 2, onehot, 1.2 * a - 0.1)))
    return a.astype(np.float32)


def converging_policy(rng, continuous: bool, p_random: float = 0.2):
    """A closed-loop policy for the twin pushing every agent towards its world's centroid.

    Agents then press into each other for the whole episode, so contacts persist: the softplus contact
    force balances the control force at a small penetration, and collision penalties keep coming. With
    probability ``p_random`` an agent acts at random instead. The twin runs it and records the actions;
    mpe2 replays them, so any divergence shows up as a mismatch.
    """

    def policy(pos: np.ndarray) -> np.ndarray:
        w, n = pos.shape[:2]
        d = pos.mean(axis=1, keepdims=True) - pos  # (W, N, 2) towards the centroid
        if continuous:
            push = np.stack([np.zeros((w, n)), np.maximum(-d[..., 0], 0), np.maximum(d[..., 0], 0),
                             np.maximum(-d[..., 1], 0), np.maximum(d[..., 1], 0)], axis=-1)
            push = push / np.abs(d).max(axis=-1, keepdims=True)
        else:
            push = np.where(np.abs(d[..., 0]) > np.abs(d[..., 1]), np.where(d[..., 0] < 0, 1, 2),
                            np.where(d[..., 1] < 0, 3, 4))
        noise = action_sequence(rng, w, 1, n, continuous)[0]
        use_noise = rng.random((w, n)) < p_random
        if continuous:
            use_noise = use_noise[..., None]
        return np.where(use_noise, noise, push).astype(noise.dtype)

    return policy


def kinematics(state) -> np.ndarray:
    """Positions and velocities stacked: (2, N, 2) for one world, (2, B, N, 2) for a batch."""
    return np.stack([state.agent_pos, state.agent_vel])


def run_mpe(env, continuous, state, actions, episode_len=25, max_speed=None):
    """One mpe2 episode from ``state``; per step: (pos, vel) before the action, observations, rewards."""
    e = MpeEnv(env, episode_len=episode_len, continuous=continuous)
    e.reset(seed=0)
    if max_speed is not None:
        for agent in e.world.agents:
            agent.max_speed = max_speed
    pos, vel, lm, target = state
    obs = e.set_state(pos, lm, agent_vel=vel, target=int(target))
    trace = []
    for a in actions:
        before = kinematics(e.world_state())
        nxt, rew = e.step(a)
        trace.append((before, obs, rew))
        obs = nxt
    trace.append((kinematics(e.world_state()), obs, None))
    e.close()
    return trace


def assert_twin_equals_mpe(env, continuous, states, actions, episode_len=25, max_speed=None, tol=TOL):
    """Run the twin (all worlds at once) and mpe2 (world by world); compare every step; return rewards.

    ``actions``: an array (T, W, N[, 5]) or a policy(agent_pos (W, N, 2)) -> actions evaluated on the twin.
    """
    pos, vel, lm, target = states
    w = pos.shape[0]
    twin = Twin(env, w, episode_len=episode_len, continuous=continuous, max_speed=max_speed)
    twin_obs = twin.set_state(pos, lm, agent_vel=vel, target=target)
    twin_trace, taken = [], []
    for t in range(episode_len):
        state = twin.state()
        before = kinematics(state)
        a = actions(state.agent_pos) if callable(actions) else actions[t]
        taken.append(a)
        nxt, rew = twin.step(a)
        twin_trace.append((before, twin_obs, rew))
        twin_obs = nxt
    twin_trace.append((kinematics(twin.state()), twin_obs, None))
    assert twin.done
    actions = np.stack(taken)
    all_rewards = []
    for i in range(w):
        ref = run_mpe(env, continuous, (pos[i], vel[i], lm[i], target[i]), actions[:, i], episode_len, max_speed)
        for t, ((p_ref, o_ref, r_ref), (p_tw, o_tw, r_tw)) in enumerate(zip(ref, twin_trace, strict=True)):
            where = f"{env} world {i} step {t}"
            np.testing.assert_allclose(p_tw[..., i, :, :], p_ref, rtol=0, atol=tol, err_msg=f"{where} pos/vel")
            for k, (oa, ob) in enumerate(zip(o_ref, o_tw, strict=True)):
                assert ob[i].dtype == oa.dtype == np.float32
                np.testing.assert_allclose(ob[i], oa, rtol=0, atol=tol, err_msg=f"{where} obs {k}")
            if r_ref is not None:
                np.testing.assert_allclose(r_tw[i], r_ref, rtol=0, atol=tol, err_msg=f"{where} reward")
                all_rewards.append(r_ref)
    return np.array(all_rewards)


@pytest.mark.parametrize("continuous", FORMATS)
@pytest.mark.parametrize("env", ENVS)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_twin_equals_mpe2_random_starts(env, continuous, seed):
    rng = np.random.default_rng(100 + seed)
    states = starts(env, rng, 12, crowded=False)
    assert_twin_equals_mpe(env, continuous, states, action_sequence(rng, 12, 25, 3, continuous))


@pytest.mark.parametrize("continuous", FORMATS)
@pytest.mark.parametrize("env", ENVS)
@pytest.mark.parametrize("seed", [7, 8])
def test_twin_equals_mpe2_crowded_starts(env, continuous, seed):
    rng = np.random.default_rng(seed)
    states = starts(env, rng, 16, crowded=True)
    rewards = assert_twin_equals_mpe(env, continuous, states, converging_policy(rng, continuous))
    if env == "spread":
        # agents' rewards differ only through collision penalties: many steps had overlaps, not just the first
        assert (np.ptp(rewards, axis=1) > 0.1).sum() >= 15


@pytest.mark.parametrize("continuous", FORMATS)
def test_twin_is_bit_identical_in_persistent_contact(continuous):
    """Stronger than 1e-9: the same arithmetic in the same order gives the same bits (same numpy, same
    machine). Summing a pair's contact forces in another order, or taking the action difference in float64,
    already breaks this, though the former stays below 1e-9 over 25 steps."""
    rng = np.random.default_rng(9)
    states = starts("spread", rng, 8, crowded=True)
    assert_twin_equals_mpe("spread", continuous, states, converging_policy(rng, continuous), tol=0.0)


def test_contact_forces_matter_in_crowded_spread():
    """Guard against a vacuous comparison: without contact forces the crowded trajectories would differ."""
    rng = np.random.default_rng(7)
    pos, vel, lm, target = starts("spread", rng, 8, crowded=True)
    twin = Twin("spread", 8, continuous=False)
    twin.set_state(pos, lm, agent_vel=vel)
    twin.step(np.zeros((8, 3), dtype=np.int64))
    drift = pos + vel * 0.1
    expected_vel = vel * 0.75
    s = twin.state()
    np.testing.assert_array_equal(s.agent_pos, drift)  # positions use the old velocity
    assert np.abs(s.agent_vel - expected_vel).max() > 0.05  # contact pushed the agents apart


def test_twin_equals_mpe2_from_seeded_resets():
    """mpe2_initial_state replays reset(seed); the twin from it follows mpe2's seeded episode exactly."""
    rng = np.random.default_rng(3)
    for env in ENVS:
        seeds = [11, 12, 13]
        states = [mpe2_initial_state(env, s) for s in seeds]
        for s, st in zip(seeds, states, strict=True):
            e = MpeEnv(env)
            e.reset(seed=s)
            got = e.world_state()
            np.testing.assert_array_equal(got.agent_pos, st.agent_pos)
            np.testing.assert_array_equal(got.landmark_pos, st.landmark_pos)
            assert got.target == st.target
            e.close()
        stacked = (np.stack([s.agent_pos for s in states]), np.stack([s.agent_vel for s in states]),
                   np.stack([s.landmark_pos for s in states]), np.array([s.target for s in states]))
        assert_twin_equals_mpe(env, True, stacked, action_sequence(rng, 3, 25, 3, True))


def test_twin_equals_mpe2_long_episode_and_max_speed():
    """Episodes of any length (50, as the planned attack uses) and mpe2's max_speed clip."""
    rng = np.random.default_rng(5)
    states = starts("deception", rng, 2, crowded=False)
    assert_twin_equals_mpe("deception", False, states, action_sequence(rng, 2, 50, 3, False), episode_len=50)
    states = starts("spread", rng, 3, crowded=True)
    assert_twin_equals_mpe("spread", True, states, converging_policy(rng, True), max_speed=0.4)


@pytest.mark.parametrize("env", ENVS)
def test_adapter_world_state_and_metric_inputs_shapes(env):
    spec = env_spec(env)
    e = MpeEnv(env, continuous=False)
    obs = e.reset(seed=1)
    assert e.agents == spec.agents
    assert [o.shape for o in obs] == [(k,) for k in spec.obs_sizes]
    assert all(o.dtype == np.float32 for o in obs)
    s = e.world_state()
    assert s.agent_pos.shape == (spec.n_agents, 2) and s.agent_pos.dtype == np.float64
    assert s.agent_vel.shape == (spec.n_agents, 2)
    assert s.landmark_pos.shape == (spec.n_landmarks, 2) and s.landmark_pos.dtype == np.float64
    assert s.target in (range(spec.n_landmarks) if spec.has_target else (-1,))
    # the metric inputs: agent-to-landmark squared distances, agent-to-target squared distances
    d2 = ((s.agent_pos[:, None] - s.landmark_pos[None]) ** 2).sum(-1)
    assert d2.shape == (spec.n_agents, spec.n_landmarks)
    if spec.has_target:
        assert d2[:, s.target].shape == (spec.n_agents,)
    a = np.array([1, 2, 4])
    vec = executed_actions(a, continuous=False)
    assert vec.shape == (3, 5) and vec.dtype == np.float32 and (vec.argmax(1) == a).all()
    obs, rew = e.step(a)
    assert rew.shape == (spec.n_agents,) and rew.dtype == np.float64
    assert e.world_state().t == 1
    e.close()


@pytest.mark.parametrize("env", ENVS)
def test_twin_reset_distribution_and_guards(env):
    spec = env_spec(env)
    twin = Twin(env, 512)
    obs = twin.reset(np.random.default_rng(0))
    assert [o.shape for o in obs] == [(512, k) for k in spec.obs_sizes]
    s = twin.state()
    assert s.agent_pos.shape == (512, spec.n_agents, 2) and np.abs(s.agent_pos).max() <= 1
    assert s.landmark_pos.shape == (512, spec.n_landmarks, 2) and not s.agent_vel.any()
    if spec.has_target:
        assert set(np.unique(s.target)) == set(range(spec.n_landmarks))
    else:
        assert (s.target == -1).all()
    with pytest.raises(ValueError):
        twin.step(np.zeros((512, spec.n_agents), dtype=np.float32))
    for _ in range(25):
        twin.step(np.full((512, spec.n_agents, 5), 0.5, dtype=np.float32))
    with pytest.raises(RuntimeError):
        twin.step(np.full((512, spec.n_agents, 5), 0.5, dtype=np.float32))


@pytest.mark.parametrize("env", ENVS)
def test_every_rollout_starts_where_mpe2s_seeded_reset_does(env):
    """The one seed-to-state path: for a seed, the twin batch that every rollout (datasets, sweeps,
    calibrations, clean team evaluation) starts from holds the world, and gives the observations, that
    mpe2's own ``reset(seed)`` gives."""
    from marlguard.generator.envs.backends import TwinBatch
    from marlguard.generator.rollout import evaluate as ev
    from marlguard.streams.seeds import seed_range

    seeds = np.array([0, 1, 17, seed_range("team_evaluation").start, seed_range("sweeps").start + 3])
    batch = TwinBatch(env, seeds, 25)
    state = batch.state()
    for k, seed in enumerate(seeds):
        e = MpeEnv(env)
        obs = e.reset(seed=int(seed))
        ref = e.world_state()
        e.close()
        for name in ("agent_pos", "agent_vel", "landmark_pos"):
            np.testing.assert_array_equal(getattr(state, name)[k], getattr(ref, name), err_msg=f"seed {seed} {name}")
        assert state.target[k] == ref.target and state.t == ref.t == 0
        for i, o in enumerate(obs):
            np.testing.assert_array_equal(batch.obs[i][k], o, err_msg=f"seed {seed} agent {i}")
    n = env_spec(env).n_agents
    ro = ev.rollout(lambda o: np.zeros((len(o[0]), n, 5), np.float32), env, seeds, episode_len=1)
    np.testing.assert_array_equal(ro["agent_pos"][:, 0], state.agent_pos)
    np.testing.assert_array_equal(ro["landmark_pos"], state.landmark_pos)
    np.testing.assert_array_equal(ro["target"], state.target)
