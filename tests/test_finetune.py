"""Fine-tuning a trained team (`marlguard train --init TEAM_DIR --execution sampled`) and the policy figures
(entropy, second-best share) reported before and after."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from marlguard.generator.maddpg.learner import relax
from marlguard.generator.maddpg.team import TeamLoadError, load_shipped, load_team, shipped_team_dir
from marlguard.generator.maddpg.train import TrainConfig, train
from marlguard.generator.rollout import evaluate as ev
from marlguard.streams import metrics
from marlguard.tools.cli import main
from marlguard.tools.lab.team_report import team_report

TINY = ["--episodes", "64", "--worlds", "16", "--eval-every", "64", "--quiet", "--set", "warmup_episodes=32",
        "--set", "critic_warmup_updates=10", "--set", "eval_episodes=20", "--set", "final_eval_episodes=20",
        "--set", "validate_init=false"]


def _actor_params(team) -> np.ndarray:
    return np.concatenate([p.detach().numpy().ravel() for _, a in team.groups for p in a.parameters()])


def test_init_and_sampled_execution_fine_tune_the_shipped_team(tmp_path):
    """A few updates from the shipped deception team under sampled execution: the manifest records the mode, the
    init team and the critic warm-up; the team moved from its init; a second fine-tune loads the saved critics."""
    init = load_shipped("deception")
    out = tmp_path / "ft"
    argv = ["train", "--env", "deception", "--init", str(shipped_team_dir("deception")), "--execution", "sampled",
            "--out", str(out), *TINY]
    assert main(argv) == 0
    man = json.loads((out / "manifest.json").read_text())
    assert man["trained_execution"] == "sampled" and man["validation_execution"] == "sampled"
    assert man["init_team_id"] == init.team_id and man["critics"] == "warm-up"
    assert man["critic_warmup_updates"] == 10 and man["updates_run"] > 10
    assert man["config"]["eval_temperatures"] == [1.0] and man["temperature"] == 1.0  # no sharpening
    assert man["config"]["actor_relax"] == man["config"]["target_relax"] == "gumbel_hard"
    assert set(man["metrics_sampled"]) == set(man["metrics"]) and man["metrics_sampled"] != man["metrics"]
    team = load_team(out, env="deception")
    assert team.team_id == man["team_id"] != init.team_id
    assert team.action_gain == init.action_gain
    assert not np.allclose(_actor_params(team), _actor_params(init))
    again = tmp_path / "ft2"
    assert main(["train", "--env", "deception", "--init", str(out), "--execution", "sampled", "--out", str(again),
                 *TINY]) == 0
    man2 = json.loads((again / "manifest.json").read_text())
    assert man2["critics"] == "loaded" and man2["init_team_id"] == team.team_id and "critic_warmup_updates" not in man2


def test_init_refuses_a_team_that_does_not_fit(tmp_path, capsys):
    argv = ["train", "--env", "deception", "--init", str(shipped_team_dir("spread")), "--out", str(tmp_path / "x"),
            *TINY]
    assert main(argv) == 2
    assert "is for env 'spread', not 'deception'" in capsys.readouterr().err
    cfg = TrainConfig(env="deception", episodes=16, init=str(shipped_team_dir("deception")))  # gain 1, team's 2
    with pytest.raises(TeamLoadError, match="action gain 2"):
        train(cfg, tmp_path / "y", progress=False)


def test_sampled_exploration_and_the_straight_through_relaxation_are_one_hot_draws_of_pi():
    z = torch.tensor([[0.0, 2.0, 1.0, 0.0, -1.0]], requires_grad=True)
    x = relax(z.repeat(20000, 1), "gumbel_hard", gain=2.0)
    assert torch.all(x.detach().sum(-1) == 1) and torch.all((x.detach() == 0) | (x.detach() == 1))
    freq = x.detach().mean(0).numpy()
    np.testing.assert_allclose(freq, torch.softmax(z, -1).detach().numpy()[0], atol=0.015)
    x[:, 1].sum().backward()  # the gradient is the Gumbel-softmax one, not zero
    assert z.grad is not None and float(z.grad.abs().sum()) > 0


def test_policy_spread_definitions():
    uniform, onehot = np.full(5, 0.2), np.eye(5)[1]
    np.testing.assert_allclose(metrics.policy_entropy([uniform, onehot]), [np.log(5), 0.0], atol=1e-12)
    probs = np.array([[0.9, 0.06, 0.02, 0.01, 0.01], [0.97, 0.01, 0.01, 0.005, 0.005], [0.5, 0.5, 0, 0, 0]])
    np.testing.assert_allclose(metrics.second_best(probs), [0.06, 0.01, 0.5])
    figs = metrics.policy_spread(probs)
    assert figs["second_best_share"] == pytest.approx(2 / 3) and figs["rows"] == 3
    assert figs["entropy"] == pytest.approx(metrics.policy_entropy(probs).mean())


def test_team_report_matches_the_evaluation_and_measures_the_policy():
    team = load_shipped("deception")
    rep = team_report(team, 40, "sampled")
    m = ev.evaluate(team.probs, "deception", 40, execution="sampled")
    for k in ("coop_dist", "adversary_dist", "deceive_frac", "team_return", "adv_over_coop"):
        assert rep["metrics"][k]["mean"] == pytest.approx(m[k], rel=1e-12), k
        assert 0 < rep["metrics"][k]["ci95"] < np.inf
    assert rep["metrics"]["adversary_return"]["mean"] < 0  # the adversary is rewarded for nearing the target
    pol = rep["policy"]
    assert set(pol) == {"good", "adversary"} and pol["good"]["rows"] == 40 * 25 * 2
    assert 0 < pol["good"]["entropy"] < np.log(5) and 0 < pol["good"]["second_best_share"] < 1


def test_landmarks_covered_needs_different_agents():
    lm = np.array([[[0.0, 0.0], [1.0, 0.0]]] * 3)
    agents = np.array([[[5, 5], [0.1, 0], [0.9, 0]],  # each landmark its own good agent: covered
                       [[5, 5], [0.1, 0], [0.05, 0]],  # both good agents at one landmark: not covered
                       [[1, 0], [0.1, 0], [5, 5]]])  # the adversary (agent 0) does not count
    np.testing.assert_array_equal(metrics.landmarks_covered(agents, lm, (1, 2)), [True, False, False])
