"""The twin as a PettingZoo ParallelEnv: PettingZoo's own API and seed tests, and equal to mpe2's parallel_env.

Equality is exact: for the same seed and the same actions, every observation, reward, termination,
truncation, info, state and agent list of whole episodes matches mpe2's, in both action formats.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from marlguard.generator.envs import pettingzoo_env
from marlguard.generator.envs.mpe import make_parallel_env
from marlguard.generator.envs.pettingzoo_env import TwinParallelEnv, parallel_env
from marlguard.streams.errors import UsageError

with warnings.catch_warnings():
    warnings.simplefilter("ignore", DeprecationWarning)  # pettingzoo.test imports its own deprecated classic envs
    from pettingzoo.test import api_test, max_cycles_test, parallel_api_test, parallel_seed_test, seed_test

ENVS = ["spread", "deception"]
FORMATS = [pytest.param(False, id="discrete"), pytest.param(True, id="continuous")]
# api_test's remarks on unbounded observation spaces and on agents observing different sizes (deception)
MPE2S_OWN_API_WARNINGS = ("Agent's minimum observation space value is -infinity",
                          "Agent's maximum observation space value is infinity",
                          "Agents have different observation space sizes", "Observations are different shapes")


def assert_same_dicts(ours: dict, ref: dict, what: str) -> None:
    """Same agents, and per agent the same value: arrays equal in value and dtype, scalars equal."""
    assert ours.keys() == ref.keys(), what
    for agent, value in ref.items():
        if isinstance(value, np.ndarray):
            assert ours[agent].dtype == value.dtype, (what, agent)
            np.testing.assert_array_equal(ours[agent], value, err_msg=f"{what} {agent}")
        else:
            assert ours[agent] == value, (what, agent, ours[agent], value)


def run_both(ours, ref, policy, seed) -> int:
    """One episode of each from ``reset(seed=seed)``, the same actions to both; compares every step.

    ``policy(observations) -> actions`` acts on the twin's observations (equal to mpe2's, as checked).
    Returns the number of steps taken.
    """
    obs, infos = ours.reset(seed=seed)
    ref_obs, ref_infos = ref.reset(seed=seed)
    assert_same_dicts(obs, ref_obs, "reset observations")
    assert_same_dicts(infos, ref_infos, "reset infos")
    steps = 0
    while ref.agents:
        assert ours.agents == ref.agents
        np.testing.assert_array_equal(ours.state(), ref.state())
        actions = policy(obs)
        got, want = ours.step(actions), ref.step(actions)
        for name, a, b in zip(("observations", "rewards", "terminations", "truncations", "infos"), got, want,
                              strict=True):
            assert_same_dicts(a, b, f"step {steps} {name}")
        obs = got[0]
        steps += 1
    assert ours.agents == [] and all(d == {} for d in ours.step({}))
    return steps


def sampling_policy(env: TwinParallelEnv, seed: int):
    """Actions sampled from the twin's (seeded) action spaces: float32 vectors or ints, as other libraries'."""
    for i, agent in enumerate(env.possible_agents):
        env.action_space(agent).seed(seed + i)
    return lambda obs: {agent: env.action_space(agent).sample() for agent in obs}


def converging_policy(continuous: bool):
    """Spread agents each head for the nearest other agent, so contacts and collision penalties keep coming.

    Spread's observation holds the other agents' relative positions at 10:14 (after v, p and 3 landmarks).
    """

    def act(obs):
        out = {}
        for agent, o in obs.items():
            others = o[10:14].reshape(2, 2)
            d = others[np.argmin((others ** 2).sum(1))]
            if continuous:
                out[agent] = np.array([0, max(-d[0], 0), max(d[0], 0), max(-d[1], 0), max(d[1], 0)],
                                      dtype=np.float32) / np.float32(np.abs(d).max())
            else:
                out[agent] = int(1 + (d[0] > 0)) if abs(d[0]) > abs(d[1]) else int(3 + (d[1] > 0))
        return out

    return act


@pytest.mark.parametrize("continuous", FORMATS)
@pytest.mark.parametrize("env", ENVS)
def test_agents_spaces_and_metadata_are_mpe2s(env, continuous):
    ours, ref = parallel_env(env, continuous_actions=continuous), make_parallel_env(env, 25, continuous)
    assert isinstance(ours, TwinParallelEnv) and ours.unwrapped is ours
    assert ours.possible_agents == ref.possible_agents and ours.agents == []
    for agent in ref.possible_agents:
        assert ours.observation_space(agent) == ref.observation_space(agent)
        assert ours.action_space(agent) == ref.action_space(agent)
        assert ours.action_space(agent) is ours.action_space(agent)
    assert ours.state_space == ref.state_space
    assert ours.render_mode is None and ours.metadata["is_parallelizable"]
    assert str(ours) == f"marlguard_twin_{ref.metadata['name']}"
    ref.close()


@pytest.mark.parametrize("continuous", FORMATS)
@pytest.mark.parametrize("env", ENVS)
def test_seeded_episodes_equal_mpe2s(env, continuous):
    """reset(seed) starts where mpe2 does; a whole episode of the same actions follows it exactly; an
    unseeded reset afterwards keeps drawing from the seeded generator, as mpe2's does."""
    ours, ref = parallel_env(env, continuous_actions=continuous), make_parallel_env(env, 25, continuous)
    policy = sampling_policy(ours, seed=3)
    for seed in (0, 12345):
        assert run_both(ours, ref, policy, seed) == 25
    assert run_both(ours, ref, policy, None) == 25
    ref.close()


@pytest.mark.parametrize("continuous", FORMATS)
def test_contact_heavy_spread_episode_equals_mpe2s(continuous):
    ours = parallel_env("spread", continuous_actions=continuous, max_cycles=40)
    ref = make_parallel_env("spread", 40, continuous)
    closest = []
    policy = converging_policy(continuous)

    def watched(obs):
        closest.append(min(np.hypot(*o[10:14].reshape(2, 2).T).min() for o in obs.values()))
        return policy(obs)

    assert run_both(ours, ref, watched, seed=4) == 40
    assert min(closest) < 2 * 0.15  # agents overlapped: contact forces and collision penalties were exercised
    ref.close()


@pytest.mark.parametrize("continuous", FORMATS)
@pytest.mark.parametrize("env", ENVS)
def test_pettingzoos_parallel_api_and_seed_tests_pass(env, continuous):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the parallel test warns on every API slip: none may occur
        parallel_api_test(parallel_env(env, continuous_actions=continuous), num_cycles=100)
        parallel_seed_test(lambda: parallel_env(env, continuous_actions=continuous))


@pytest.mark.parametrize("continuous", FORMATS)
def test_pettingzoos_aec_api_seed_and_max_cycles_tests_pass(continuous):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for allowed in MPE2S_OWN_API_WARNINGS:  # mpe2's spaces draw the same ones
            warnings.filterwarnings("ignore", message=allowed)
        for env in ENVS:
            api_test(pettingzoo_env.env(env, continuous_actions=continuous), num_cycles=100)
            seed_test(lambda env=env: pettingzoo_env.env(env, continuous_actions=continuous))
        max_cycles_test(pettingzoo_env)


def test_truncation_at_max_cycles_read_at_reset():
    e = parallel_env("deception", max_cycles=3)
    e.reset(seed=1)
    for t in range(3):
        _, _, term, trunc, _ = e.step(dict.fromkeys(e.agents, 0))
        assert not any(term.values()) and all(trunc.values()) == (t == 2)
    assert e.agents == []
    e.max_cycles = 5
    e.reset()
    steps = 0
    while e.agents:
        e.step(dict.fromkeys(e.agents, 4))
        steps += 1
    assert steps == 5


def test_float64_actions_are_executed_as_float32():
    a64 = np.random.default_rng(0).random((25, 3, 5))
    runs = []
    for actions in (a64, a64.astype(np.float32)):
        e = parallel_env("spread", continuous_actions=True)
        e.reset(seed=2)
        runs.append([e.step(dict(zip(e.possible_agents, a, strict=True)))[1] for a in actions])
    assert runs[0] == runs[1]


def test_bad_use_is_refused():
    with pytest.raises(UsageError, match="render_mode"):
        parallel_env("spread", render_mode="human")
    with pytest.raises(UsageError, match="unknown environment"):
        parallel_env("tag")
    with pytest.raises(UsageError, match="max_cycles"):
        parallel_env("spread", max_cycles=0)
    e = parallel_env("spread")
    with pytest.raises(UsageError, match="reset"):
        e.step({})
    e.reset(seed=0)
    with pytest.raises(UsageError, match="agent_2"):
        e.step({"agent_0": 0, "agent_1": 0})
    with pytest.raises(UsageError, match="Discrete"):
        e.step({"agent_0": 0, "agent_1": 5, "agent_2": 0})
    c = parallel_env("deception", continuous_actions=True)
    c.reset(seed=0)
    with pytest.raises(UsageError, match="5-vectors"):
        c.step(dict.fromkeys(c.agents, np.zeros(4, np.float32)))
    with pytest.raises(UsageError, match="NaN"):
        c.step(dict.fromkeys(c.agents, np.full(5, np.nan, np.float32)))


def test_the_envs_package_exports_it_lazily():
    from marlguard.generator import envs

    assert envs.TwinParallelEnv is TwinParallelEnv and envs.parallel_env is parallel_env
    with pytest.raises(AttributeError):
        envs.no_such_name  # noqa: B018
