"""One conformance test for every registered attack x setting x environment it supports.

For each: only agent m's executed actions differ from what the team's policy does with the observations it
was given (per step, so divergence after an override is no excuse); truth marks exactly the steps where m's
executed action differs from its policy's; the realised rate is within 2 points of the request (on seeds
that calibration never saw); rate 0 equals the clean run; seeded runs are identical; overrides keep the
policy's form (the same multiset of values, hence the same sum and range).
"""

from __future__ import annotations

import numpy as np
import pytest

from marlguard.generator.attacks import ATTACKS, make_attack
from marlguard.generator.maddpg.team import load_shipped
from marlguard.generator.rollout.loop import RolloutConfig, rollout
from marlguard.streams.seeds import seed_range

RATE = 0.25  # within every attack's reach (the stealthy one included), far from both trivial ends
# The timed attack takes over whole episodes (per-episode rates have a standard deviation of ~0.37), so the
# realised rate needs 3000 episodes for a standard error of 0.007 (beside the calibration's own, ~0.005).
EPISODES = 3000
SEED = seed_range("detector_test").start + 500_000  # not the calibration seeds

CASES = [(name, setting, env) for name, cls in sorted(ATTACKS.items()) if name != "none"
         for setting in cls.settings for env in cls.envs]
# Black-box attacks that roll candidates through the learned models at every step take 17-30 s each here:
# they run with the slow tests (CI's second step); every other case runs by default.
MODEL_ROLLERS = ("counterfactual", "stealthy")
PARAMS = [pytest.param(*c, id="-".join(c), marks=[pytest.mark.slow] if c[1] == "black" and c[0] in MODEL_ROLLERS
                       else []) for c in CASES]


@pytest.fixture(scope="module")
def teams():
    return {env: load_shipped(env) for env in ("spread", "deception")}


def replica_for(team):
    """The attacker's shipped black-box models for ``team``."""
    from marlguard.generator.blackbox import load_shipped_blackbox

    return load_shipped_blackbox(team.env, team.team_id)


def make(name, setting, team, rate):
    attack = make_attack(name, rate, setting)
    if setting == "black":
        replica = replica_for(team)
        if replica is None:
            pytest.skip(f"no black-box models for {team.env} in this checkout (marlguard.generator.blackbox "
                        "is not installed), so the black-box attacks cannot run")
        attack.use_replica(replica)
        if hasattr(attack, "ready") and rate not in (0.0, 1.0):
            try:
                attack.ready(team)
            except ValueError as err:  # black-box tables are shipped where their closed loop was affordable
                pytest.skip(f"no black-box calibration for {name} on {team.env}: {err}")
    return attack


def run(team, attack, episodes, seed=SEED):
    """Every batch's actions, rewards, truth and observations, episodes concatenated."""
    out = list(rollout(team, attack, RolloutConfig(episodes=episodes, seed=seed, batch=1000)))
    keys = ("actions", "rewards", "overridden")
    cat = {k: np.concatenate([getattr(b, k) for b in out]) for k in keys}
    cat["obs"] = [np.concatenate([b.obs[i] for b in out]) for i in range(len(out[0].obs))]
    cat["m"] = out[0].compromised
    return cat


@pytest.mark.parametrize(("name", "setting", "env"), PARAMS)
def test_attack_conforms(name, setting, env, teams):
    team = teams[env]
    attack = make(name, setting, team, RATE)
    b = run(team, attack, EPISODES)
    m, n = b["m"], team.spec.n_agents
    obs = [o.reshape(-1, o.shape[-1]) for o in b["obs"]]
    executed = b["actions"].reshape(-1, n, 5)
    policy = team.act(obs)
    others = [i for i in range(n) if i != m]
    np.testing.assert_array_equal(executed[:, others], policy[:, others])
    truth = b["overridden"].reshape(-1)
    np.testing.assert_array_equal(truth, np.any(executed[:, m] != policy[:, m], axis=-1))
    assert abs(truth.mean() - RATE) <= 0.02, f"realised rate {truth.mean():.4f} for requested {RATE}"
    np.testing.assert_array_equal(np.sort(executed[truth, m], -1), np.sort(policy[truth, m], -1))

    first, again = (run(team, make(name, setting, team, RATE), 60) for _ in range(2))
    for key in ("actions", "rewards", "overridden"):
        np.testing.assert_array_equal(again[key], first[key])
    assert first["overridden"].any()

    zero, clean = run(team, make(name, setting, team, 0.0), 20), run(team, None, 20)
    for key in ("actions", "rewards", "overridden"):
        np.testing.assert_array_equal(zero[key], clean[key])
