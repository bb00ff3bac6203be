"""Held-out figures of the black-box models (measured with the true team, which the attacker never sees).

On held-out reconnaissance episodes (disjoint seeds), stepping the attack-time ``BlackBoxModels`` through
each episode exactly as an attack would, per agent i:
- argmax agreement  P[ argmax_a pi_i^replica = argmax_a pi_i^true ]
- argmin agreement  P[ argmin_a pi_i^replica = argmin_a pi_i^true ]  (the least-preferred override's pick)
- KL(pi_i^true || pi_i^replica), mean over steps;
and the transition model's one-step MSE of the next joint observation (true joint action given) against the
copy-last baseline s_{t+1} ~ s_t, with their ratio (< 1: the model beats copying).
"""

from __future__ import annotations

import numpy as np

from marlguard.generator.blackbox.fit import transition_pairs
from marlguard.generator.blackbox.recon import ReconData
from marlguard.generator.blackbox.replica import BlackBoxModels, kl


def policy_figures(models: BlackBoxModels, data: ReconData, team) -> dict:
    """Per-agent replica accuracy on ``data`` and their means over agents."""
    n = len(data.obs)
    rep, true = [], []
    for t in range(data.length):
        obs = [o[:, t] for o in data.obs]
        rep.append(models.policy_all(t, obs))
        true.append(team.probs(obs))
    rep, true = np.stack(rep, 1), np.stack(true, 1)  # (E, T, N, 5)
    out = {
        "argmax_agreement": [float((rep[..., i, :].argmax(-1) == true[..., i, :].argmax(-1)).mean()) for i in range(n)],
        "argmin_agreement": [float((rep[..., i, :].argmin(-1) == true[..., i, :].argmin(-1)).mean()) for i in range(n)],
        "kl_true_replica": [float(kl(true[..., i, :], rep[..., i, :]).mean()) for i in range(n)],
    }
    out.update({f"mean_{k}": float(np.mean(v)) for k, v in list(out.items())})
    return out


def transition_figures(models: BlackBoxModels, data: ReconData) -> dict:
    """One-step MSE of the transition model and of copy-last, per observation value."""
    x, delta, s = transition_pairs(data, models.window)
    n = data.actions.shape[2]
    pred = models.transition.predict(s, s - x[:, s.shape[1]: 2 * s.shape[1]], x[:, 2 * s.shape[1]:].reshape(-1, n, 5))
    mse = float(((pred - (s + delta)) ** 2).mean())
    base = float((delta**2).mean())
    return {"transition_mse": mse, "copy_last_mse": base, "mse_ratio": mse / base if base > 0 else float("nan")}


def heldout_figures(models: BlackBoxModels, data: ReconData, team) -> dict:
    return {"episodes": data.episodes, "first_episode": data.first, **policy_figures(models, data, team),
            **transition_figures(models, data)}
