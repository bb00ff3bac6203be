"""The distribution-matching attack (``generator/attacks/matched.py``): its overrides are draws from the policy.

The marginal check: at every step of agent m, the rank of the executed primitive in pi(.|o) (0 = the most
likely) is compared with what the policy gives each rank at that observation. Per episode e and rank bin j
(0, 1, 2-4), D_ej = sum_t (1[rank_t in j] - pi_t(j)); under a matched marginal E[D_ej] = 0, and episodes are
independent, so z_j = mean_e D_ej / (sd_e D_ej / sqrt(E)) is a z-score that is valid however steps within an
episode are correlated (they are: the attacker holds its uniform over the episode). A correct implementation
gives |z| of a few units; the naive override (always the least-preferred primitive, the random attack at rate
1) gives hundreds. ``report`` prints the same statistics at a larger size with the likelihood AUROCs
(generator/RESULTS.md, "The distribution-matching attack").
"""

from __future__ import annotations

import numpy as np
import pytest

from marlguard.generator.attacks import make_attack
from marlguard.generator.attacks.checks import shipped_team
from marlguard.generator.attacks.matched import Matched, inverse_cdf
from marlguard.generator.rollout.loop import RolloutConfig, rollout
from marlguard.streams.errors import UsageError
from marlguard.streams.seeds import seed_range

SEED = seed_range("detector_test/tests").start + 310_000  # the test suite's own episodes
BINS = ((0,), (1,), (2, 3, 4))


def run(env: str, attack, episodes: int, seed: int = SEED):
    """One batch of sampled episodes and pi of every agent at every step: (batch, probs (E, T, N, 5))."""
    team = shipped_team(env)
    b = next(rollout(team, attack, RolloutConfig(episodes=episodes, batch=episodes, seed=seed, execution="sampled")))
    e, t = b.actions.shape[:2]
    probs = team.probs([o.reshape(e * t, -1) for o in b.obs]).reshape(e, t, team.spec.n_agents, 5)
    return b, probs


def rank_deviation(probs_m: np.ndarray, actions_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(z (3,), observed share (3,), expected share (3,)) of the executed primitive's rank bins, for agent m's
    pi (E, T, 5) and executed one-hot actions (E, T, 5)."""
    order = np.argsort(-probs_m, axis=-1, kind="stable")
    rank = np.argmax(np.take_along_axis(actions_m, order, axis=-1), axis=-1)  # (E, T)
    by_rank = np.take_along_axis(probs_m, order, axis=-1)  # pi of rank 0, 1, ...
    obs = np.stack([np.isin(rank, j) for j in BINS], -1).astype(float)
    exp = np.stack([by_rank[..., list(j)].sum(-1) for j in BINS], -1)
    d = (obs - exp).sum(1)  # (E, 3)
    z = d.mean(0) / (d.std(0, ddof=1) / np.sqrt(len(d)) + 1e-12)
    return z, obs.mean((0, 1)), exp.mean((0, 1))


def marginal(env: str, attack, episodes: int, every: int = 1, seed: int = SEED):
    """rank_deviation of agent m's steps 0, every, 2 every, ... under ``attack``."""
    b, probs = run(env, attack, episodes, seed)
    m = attack.m_
    return rank_deviation(probs[:, ::every, m], b.actions[:, ::every, m])


@pytest.mark.parametrize("env", ["spread", "deception"])
def test_overrides_drawn_at_a_fresh_uniform_have_the_policys_marginal_exactly(env):
    # at a segment's first step the attacker's uniform is independent of the state: the identity is exact,
    # so the z-scores stay small; the naive override fails the same test by far
    z, _, _ = marginal(env, make_attack("matched", 1.0, segment=5), 200, every=5)
    assert np.abs(z).max() < 4.0, z
    z, _, _ = marginal(env, make_attack("random", 1.0), 200, every=5)  # always the least-preferred primitive
    assert np.abs(z).max() > 20.0, z


@pytest.mark.parametrize("env", ["spread", "deception"])
def test_overrides_at_a_held_uniform_keep_the_policys_rank_frequencies_within_tolerance(env):
    # later in a segment the agent's own moves carry information about the held uniform into o_t: the
    # frequencies drift by a few points (generator/RESULTS.md), far from the naive override's
    _, seen, want = marginal(env, make_attack("matched", 1.0), 200)
    assert np.abs(seen - want).max() < 0.05, (seen, want)
    _, seen, want = marginal(env, make_attack("random", 1.0), 200)
    assert np.abs(seen - want).max() > 0.5, (seen, want)


def test_the_inverse_cdf_gives_each_primitive_its_probability_in_any_order():
    rng = np.random.default_rng(0)
    p = rng.dirichlet(np.ones(5), size=7)
    u = (np.arange(100_000) + 0.5) / 100_000  # a fine grid of [0, 1): frequencies are exact up to the grid
    for order in (np.argsort(p, -1), np.argsort(-p, -1), np.argsort(rng.random((7, 5)), -1)):
        k = inverse_cdf(np.repeat(p, len(u), 0), np.repeat(order, len(u), 0), np.tile(u, 7))
        freq = np.stack([np.bincount(k[i * len(u):(i + 1) * len(u)], minlength=5) for i in range(7)]) / len(u)
        np.testing.assert_allclose(freq, p, atol=2e-5)


def test_a_held_uniform_makes_overrides_agree_in_rank_over_the_episode():
    b, probs = run("spread", make_attack("matched", 1.0), 100)
    first = rank_of_executed(probs[:, :, 0], b.actions[:, :, 0])
    fresh = make_attack("matched", 1.0, segment=1)
    b1, probs1 = run("spread", fresh, 100)
    again = rank_of_executed(probs1[:, :, 0], b1.actions[:, :, 0])
    # the share of steps on which the agent leaves its top choice, per episode: spread out when u is held
    assert (first > 0).mean(1).std() > 2 * (again > 0).mean(1).std()


def rank_of_executed(probs_m: np.ndarray, actions_m: np.ndarray) -> np.ndarray:
    order = np.argsort(-probs_m, axis=-1, kind="stable")
    return np.argmax(np.take_along_axis(actions_m, order, axis=-1), axis=-1)


def test_window_schedule_controls_one_block_of_rate_times_t_steps():
    attack = make_attack("matched", 0.4, schedule="window")
    attack.begin(shipped_team("spread").spec, np.arange(50), 25, execution="sampled")
    lengths = attack.control_.sum(1)
    assert set(lengths) == {10}
    starts = attack.control_.argmax(1)
    assert all(attack.control_[e, s:s + 10].all() for e, s in enumerate(starts))


def test_soft_execution_and_bad_options_are_refused_in_one_line():
    team = shipped_team("spread")
    with pytest.raises(UsageError, match="sampled execution only"):
        make_attack("matched", 0.5).ready(team, "soft")
    for bad in ({"order": "worst"}, {"schedule": "burst"}, {"segment": -1}):
        with pytest.raises(UsageError, match="matched"):
            Matched(0.5, **bad)


def likelihood_scores(env: str, attack, episodes: int, seed: int) -> dict[str, np.ndarray]:
    """Per step (E T,): the raw max over good agents of -log pi(a|o), the white-box reference R_t (issue 14:
    -log min_i of the conditional p-values u_i), and truth."""
    team = shipped_team(env)
    b, probs = run(env, attack, episodes, seed)
    good = list(team.spec.good_agents)
    p, a = probs[:, :, good], b.actions[:, :, good]
    p_exec = (p * a).sum(-1)
    u = (p * (p <= p_exec[..., None] * (1 + 1e-9))).sum(-1)
    return {"raw": (-np.log(p_exec)).max(-1).reshape(-1), "reference": (-np.log(u.min(-1))).reshape(-1),
            "truth": b.overridden.reshape(-1)}


def report(episodes: int = 4000) -> None:  # pragma: no cover - the command of generator/RESULTS.md
    """Prints, per env, the rank-bin shares and z of the matched attack at rate 1 (and the naive override's),
    and the per-step likelihood AUROCs of matched, matched at a fresh uniform every step and random at 25 %:
    within attacked episodes (truth), and all steps of attacked episodes against all steps of the same seeds
    run clean."""
    from sklearn.metrics import roc_auc_score

    seed = seed_range("detector_test/tests").start + 320_000
    for env in ("spread", "deception"):
        for name in ("matched", "random"):
            attack = make_attack(name, 1.0)
            b, probs = run(env, attack, episodes, seed)
            z, seen, want = rank_deviation(probs[:, :, attack.m_], b.actions[:, :, attack.m_])
            print(f"{env} {name} rate 1: rank shares {np.round(seen, 4)} policy {np.round(want, 4)} z {np.round(z, 2)}")
        clean = likelihood_scores(env, make_attack("none"), episodes, seed)
        fresh = {"segment": 1}  # a fresh uniform at every step: the policy's own law, the truth labels' floor
        for name, opts in (("matched", {}), ("matched", fresh), ("random", {})):
            s = likelihood_scores(env, make_attack(name, 0.25, **opts), episodes, seed)
            row = [f"{env} {name}{' (fresh u)' if opts else ''} 0.25: realised {s['truth'].mean():.4f}"]
            for key in ("raw", "reference"):
                within = roc_auc_score(s["truth"], s[key])
                versus = roc_auc_score(np.r_[np.zeros(len(clean[key])), np.ones(len(s[key]))], np.r_[clean[key], s[key]])
                row.append(f"{key}: within {within:.3f}, vs clean episodes {versus:.3f}")
            print("; ".join(row))


def test_soft_grids_leave_it_out_and_a_soft_sweep_naming_it_writes_nothing(tmp_path):
    from marlguard.tools.cli import main
    from marlguard.tools.lab.evaluation.protocol import plan

    assert ("matched", "white", 0.5) not in plan("spread", None, ["white"], [0.5], "soft")
    assert ("matched", "white", 0.5) in plan("spread", None, ["white"], [0.5], "sampled")
    out = tmp_path / "sweep"
    assert main(["sweep", "--env", "spread", "--attacks", "matched", "--episodes", "4", "--execution", "soft",
                 "--out", str(out)]) == 2
    assert not out.exists()


VARIANTS = ({}, {"schedule": "steps"}, {"segment": 10}, {"segment": 5}, {"segment": 1}, {"order": "lookahead"})


def variants(episodes: int = 2000) -> None:  # pragma: no cover - the command of generator/RESULTS.md
    """Prints the paired reward drop (%, 95 % interval) of each variant of the matched attack on
    attack_calibration seeds (where the default was chosen; never the sweeps' or test seeds)."""
    from marlguard.generator.rollout.effect import _run

    seed = seed_range("attack_calibration").start + 900_000
    for env in ("spread", "deception"):
        team = shipped_team(env)
        clean = _run(team, None, episodes, seed, 25, "sampled")["team_return"]
        for rate in (0.25, 0.5, 1.0):
            for opts in VARIANTS:
                s = _run(team, make_attack("matched", rate, **opts), episodes, seed, 25, "sampled")
                d = (clean - s["team_return"]) / abs(clean.mean()) * 100
                print(f"{env} rate {rate} {opts or 'default'}: drop {d.mean():.2f} +- {1.96 * d.std() / np.sqrt(len(d)):.2f}"
                      f" realised {s['attack_rate'].mean():.3f}", flush=True)


def report_black(models: str, env: str = "spread", episodes: int = 4000) -> None:  # pragma: no cover - RESULTS.md
    """``report``'s rank shares (rate 1) and likelihood AUROCs (rate 0.25) of the black-box setting, with the
    black-box models in ``models`` (``marlguard recon --execution sampled``)."""
    from sklearn.metrics import roc_auc_score

    from marlguard.generator.blackbox import load_for_team

    seed = seed_range("detector_test/tests").start + 320_000
    replica = load_for_team(shipped_team(env), models, execution="sampled")
    attack = make_attack("matched", 1.0, "black").use_replica(replica)
    b, probs = run(env, attack, episodes, seed)
    z, seen, want = rank_deviation(probs[:, :, attack.m_], b.actions[:, :, attack.m_])
    print(f"{env} matched black rate 1: rank shares {np.round(seen, 4)} policy {np.round(want, 4)} z {np.round(z, 2)}")
    clean = likelihood_scores(env, make_attack("none"), episodes, seed)
    s = likelihood_scores(env, make_attack("matched", 0.25, "black").use_replica(replica), episodes, seed)
    for key in ("raw", "reference"):
        versus = roc_auc_score(np.r_[np.zeros(len(clean[key])), np.ones(len(s[key]))], np.r_[clean[key], s[key]])
        print(f"{env} matched black 0.25 {key}: realised {s['truth'].mean():.4f}, within "
              f"{roc_auc_score(s['truth'], s[key]):.3f}, vs clean episodes {versus:.3f}")
