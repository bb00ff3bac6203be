"""MADDPG building blocks: replay ring buffer, n-step rows, symmetry augmentation, the update step."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from marlguard.generator.envs.twin import Twin
from marlguard.generator.maddpg.gumbel import gumbel_softmax, gumbel_softmax_np, softmax_np
from marlguard.generator.maddpg.learner import LearnerConfig, Maddpg, agent_groups
from marlguard.generator.maddpg.replay import ReplayBuffer
from marlguard.generator.maddpg.symmetry import ACT_PERMS, MATS, Symmetry
from marlguard.generator.maddpg.train import _add_n_step
from marlguard.streams.envspec import env_spec


def test_replay_ring():
    buf = ReplayBuffer(5, 2, 1)
    for k in range(3):
        x = np.full((2, 2), k, np.float32)
        buf.add(x, np.zeros((2, 1, 5), np.float32), np.full((2, 1), k), x + 1, 0.9)
    assert len(buf) == 5 and buf.pos == 1
    assert sorted(buf.obs[:, 0].tolist()) == [0, 1, 1, 2, 2]  # the oldest row was overwritten
    o, a, r, o2, d = buf.sample(64, np.random.default_rng(0))
    assert o.shape == (64, 2) and a.shape == (64, 5) and np.all(o2 == o + 1) and np.allclose(d, 0.9)
    np.testing.assert_array_equal(r[:, 0], o[:, 0])


def test_n_step_rows():
    buf = ReplayBuffer(100, 1, 1)
    t_len, gamma = 4, 0.5
    obs = [np.full((1, 1), t, np.float32) for t in range(t_len + 1)]
    act = [np.zeros((1, 1, 5), np.float32)] * t_len
    rew = [np.full((1, 1), 1.0)] * t_len
    _add_n_step(buf, obs, act, rew, 3, gamma)
    np.testing.assert_allclose(buf.rew[:4, 0], [1.75, 1.75, 1.5, 1.0])
    np.testing.assert_allclose(buf.next_obs[:4, 0], [3, 4, 4, 4])
    np.testing.assert_allclose(buf.disc[:4], [0.125, 0.125, 0.25, 0.5])


def test_gumbel():
    z = torch.tensor([[0.0, 3.0, 0.0, 0.0, 0.0]]).repeat(20000, 1)
    y = gumbel_softmax(z, tau=0.01)
    freq = y.argmax(-1).bincount(minlength=5).float() / len(y)
    np.testing.assert_allclose(freq.numpy(), softmax_np(z[0].numpy()), atol=0.02)
    s = gumbel_softmax_np(np.zeros((3, 5)), np.random.default_rng(0))
    np.testing.assert_allclose(s.sum(-1), 1.0)


@pytest.mark.parametrize("env", ["spread", "deception"])
def test_symmetry_is_a_symmetry_of_the_twin(env):
    """Transforming a state, the action and the next state commutes with stepping the twin."""
    b, rng = 32, np.random.default_rng(0)
    tw = Twin(env, b)
    tw.reset(rng)
    for _ in range(3):
        tw.step(rng.random((b, 3, 5)))
    st = tw.state()
    jo = np.concatenate(tw.observe(), 1)
    a = rng.random((b, 3, 5)).astype(np.float32)
    jo2 = np.concatenate(tw.step(a)[0], 1)
    r = tw.scenario.rewards(tw.state().agent_pos, st.landmark_pos, st.target, tw._pairs)
    sym = Symmetry(env, tw.obs_sizes)
    g = rng.integers(0, 8, b)
    sig = sym.lm_perms[rng.integers(0, len(sym.lm_perms), b)]
    o_t, a_t = sym.transform(jo, a.reshape(b, -1), g, sig)
    o2_t, _ = sym.transform(jo2, a.reshape(b, -1), g, sig)
    rot = lambda x: np.einsum("bij,bnj->bni", MATS[g], x)  # noqa: E731
    lm = np.take_along_axis(rot(st.landmark_pos), sig[:, :, None].repeat(2, 2), 1)
    tgt = np.argsort(sig, 1)[np.arange(b), st.target] if env_spec(env).has_target else None
    tw2 = Twin(env, b)
    np.testing.assert_array_equal(np.concatenate(tw2.set_state(rot(st.agent_pos), lm, rot(st.agent_vel), tgt), 1), o_t)
    o2b, r2 = tw2.step(a_t.reshape(b, 3, 5))
    np.testing.assert_array_equal(np.concatenate(o2b, 1), o2_t)
    np.testing.assert_allclose(r2, r, atol=1e-12)
    # the batched linear form equals the reference
    w_o, w_a = sym._matrices(jo.shape[1])
    o_c, a_c, _, _, _ = sym(jo, a.reshape(b, -1), None, jo2, None, np.random.default_rng(1), chunks=b)
    c = np.random.default_rng(1).integers(0, len(w_o), b)
    np.testing.assert_allclose(o_c, np.einsum("bi,bij->bj", jo, w_o[c]), atol=1e-6)
    assert ACT_PERMS.shape == (8, 5) and np.all(ACT_PERMS[:, 0] == 0)


def test_groups_and_update_learns():
    assert agent_groups((0, 0, 0), True) == [(0, 1, 2)]
    assert agent_groups((1, 0, 0), True) == [(0,), (1, 2)]
    assert agent_groups((1, 0, 0), False) == [(0,), (1,), (2,)]
    torch.manual_seed(0)
    sizes = env_spec("deception").obs_sizes
    m = Maddpg(sizes, (1, 0, 0), True, LearnerConfig(twin_critic=True, policy_delay=2, agent_id=True))
    rng = np.random.default_rng(0)
    n = 512
    obs = rng.normal(size=(n, sum(sizes))).astype(np.float32)
    act = rng.random((n, 15)).astype(np.float32)
    rew = np.stack([obs[:, 0], obs[:, 8], obs[:, 8]], 1).astype(np.float32)  # a learnable reward
    first = m.update(obs, act, rew, obs, np.zeros(n, np.float32))
    for _ in range(150):
        last = m.update(obs, act, rew, obs, np.zeros(n, np.float32))
    assert last["q_loss1"] < 0.3 * first["q_loss1"] and m.n_updates == 151
    assert m.logits(torch.from_numpy(obs[:4])).shape == (4, 3, 5)
