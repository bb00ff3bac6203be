"""Damage at the alarm budget: the attack stopped at each episode's alarm, on the shipped team."""

from __future__ import annotations

import numpy as np

from marlguard.generator.rollout.loop import RolloutConfig, rollout
from marlguard.tools.lab.evaluation.alarm_budget import StopAtAlarm
from marlguard.tools.lab.generate import GenerateConfig, prepare

SEED, EPISODES = 7_000_123, 12


def _returns(team, attack) -> np.ndarray:
    cfg = RolloutConfig(episodes=EPISODES, seed=SEED, batch=EPISODES)
    return np.concatenate([b.summaries()["team_return"] for b in rollout(team, attack, cfg)])


def test_an_attack_stopped_before_it_starts_is_the_clean_team_and_never_stopped_is_the_attack():
    team, attack = prepare(GenerateConfig(env="spread", attack="random", rate=0.5))
    clean = _returns(team, None)
    attacked = _returns(team, attack)
    assert not np.allclose(clean, attacked)
    np.testing.assert_array_equal(_returns(team, StopAtAlarm(attack, {})), attacked)
    never = {SEED + k: -1 for k in range(EPISODES)}  # an alarm "before step 0": no override ever executes
    np.testing.assert_array_equal(_returns(team, StopAtAlarm(attack, never)), clean)
    half = {SEED + k: 12 for k in range(0, EPISODES, 2)}  # every other episode stopped after step 12
    got = _returns(team, StopAtAlarm(attack, half))
    np.testing.assert_array_equal(got[1::2], attacked[1::2])
    assert not np.array_equal(got[0::2], attacked[0::2])


def test_the_detector_aware_attack_predicts_the_sets_offline_scores_and_stays_mostly_quiet(tmp_path):
    """The evasive attack's oracle judges each step as the offline scorer will (same windows, same scores), and
    its overrides keep the set's per-step scores at or below the threshold wherever it overrides."""
    from marlguard.detector.features import step_features
    from marlguard.detector.modelsets.model_set import load_model_set
    from marlguard.detector.modelsets.shipped import shipped_model_set_dir
    from marlguard.detector.offline.scoring import score_dataset
    from marlguard.streams.datasets.dataset import read_dataset
    from marlguard.tools.lab.evaluation import alarm_budget as ab
    from marlguard.tools.lab.evaluation.evasive import SetOracle

    ms = load_model_set(shipped_model_set_dir("spread", "sampled"))
    team, attack = ab._attack_for("spread", ("evasive", "white", 1.0), ms, "sampled")
    predicted = np.zeros((EPISODES, 25))
    judge = SetOracle.judge

    def commit(self, t, obs, joint):  # what the oracle expects the set to score for the step as executed
        x, mask = self._windows(t, step_features(obs, joint))
        predicted[:, t] = self.ms.models[self.ms.primary].score(x, mask)
        _, self.cusum = judge(self, t, obs, joint)
        self.rows[:, t + self.ms.window - 1] = step_features(obs, joint)

    attack.oracle.commit = commit.__get__(attack.oracle)
    ds = read_dataset(ab._write(team, attack, EPISODES, SEED, tmp_path / "d", "sampled"))
    scores, _, _, index = score_dataset(ds, ms)
    offline = np.zeros((EPISODES, 25))
    offline[index.episode, index.t] = scores[ms.primary]
    np.testing.assert_allclose(predicted, offline, rtol=1e-6, atol=1e-6)
    over = ds.column("overridden").astype(bool)
    assert over.mean() > 0.3  # it does override, a lot
    assert np.all(scores[ms.primary][over] <= ms.models[ms.primary].threshold_)
