"""The learned linear effect of an action on the joint observation two steps later.

mpe2 integrates p_{t+1} = p_t + v_t dt, then v_{t+1} = d v_t + F(a_t) dt / mass, with F linear in the action
vector and every observation entry a difference of positions (or constant). So the change of the joint
observation s_t = (o_t^1, ..., o_t^N) obeys, without collisions, exactly

    s_{t+2} - s_{t+1} = A (s_{t+1} - s_t) + sum_i E_i a_t^i + c

and agent i's action at t moves nothing at t+1 and shifts s_{t+2} by E_i a_t^i. The attacker fits A, E_i and
c by least squares on its reconnaissance episodes (observations and executed actions only; under sampled
execution the draws vary a_t^i at given states, which identifies E_i). The counterfactual attack's
black-box rule then shifts the replicas' predicted s_{t+2} by E_m (c - e) for a candidate c against the
executed e (``BlackBoxModels.counterfactual_kl``), instead of asking the transition MLP, whose input
a_t cannot in truth change s_{t+1}: what it learned of a_t is noise. Kept as ``action_effect.json`` beside
the models, its sha256 in their manifest (``store``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from marlguard.generator.blackbox.recon import ReconData
from marlguard.streams.artifacts import read_json, write_json

FORMAT = "marlguard-action-effect/1"
FILE = "action_effect.json"


@dataclass
class ActionEffect:
    """``effect`` (N, 5, J): E_i as rows per primitive; ``damping`` (J, J) A; ``bias`` (J,) c;
    ``residual`` the held-in relative residual std of the fit (max over entries: 0 for exact physics)."""

    env: str
    team_id: str
    effect: np.ndarray
    damping: np.ndarray
    bias: np.ndarray
    episodes: int
    residual: float

    def shift(self, m: int, delta: np.ndarray) -> np.ndarray:
        """(..., J) the change of s_{t+2} when agent m's action at t changes by ``delta`` (..., 5)."""
        return np.asarray(delta, np.float64) @ self.effect[m]

    def to_json(self) -> dict:
        return {"format": FORMAT, "env": self.env, "team_id": self.team_id, "episodes": self.episodes,
                "residual": self.residual, "effect": self.effect.tolist(), "damping": self.damping.tolist(),
                "bias": self.bias.tolist()}

    def save(self, out_dir: str | Path) -> Path:
        path = Path(out_dir) / FILE
        write_json(path, self.to_json(), indent=None)
        return path


def fit_effect(recon: ReconData) -> ActionEffect:
    """Least squares of s_{t+2} - s_{t+1} on (s_{t+1} - s_t, a_t^1..a_t^N, 1) over every recon episode."""
    s = np.concatenate(recon.obs, axis=-1).astype(np.float64)  # (E, T, J)
    e, t_len, j = s.shape
    n = recon.actions.shape[2]
    if t_len < 3:
        raise ValueError(f"the action effect needs episodes of at least 3 steps, got {t_len}")
    d = s[:, 1:] - s[:, :-1]  # d[:, t] = s_{t+1} - s_t
    a = recon.actions.reshape(e, t_len, n * 5).astype(np.float64)
    x = np.concatenate([d[:, :-1], a[:, :-2], np.ones((e, t_len - 2, 1))], axis=-1).reshape(-1, j + 5 * n + 1)
    y = d[:, 1:].reshape(-1, j)
    coef, *_ = np.linalg.lstsq(x, y, rcond=None)
    residual = float(np.max((y - x @ coef).std(0) / np.maximum(y.std(0), 1e-12)))
    return ActionEffect(recon.env, recon.team_id, coef[j: j + 5 * n].reshape(n, 5, j), coef[:j].T, coef[-1],
                        e, residual)


def read_effect(path: Path, sha256: str, error: type[Exception]) -> ActionEffect:
    """The effect in ``path``, refused (``error``) unless its bytes match ``sha256``."""
    d = read_json(path, "black-box action effect", error, sha256=sha256)
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise error(f"{path} is not a black-box action effect ({FORMAT})")
    try:
        return ActionEffect(d["env"], d["team_id"], np.asarray(d["effect"], np.float64),
                            np.asarray(d["damping"], np.float64), np.asarray(d["bias"], np.float64),
                            int(d["episodes"]), float(d["residual"]))
    except (KeyError, TypeError, ValueError) as err:
        raise error(f"{path}: malformed black-box action effect ({err})") from None
