"""``policy_check``: the detector of a defender who owns the team, scoring each step by how likely the
executed action was under the team's own policy (ARCHITECTURE.md, "Definitions"; issue 14's white-box
reference).

It reads an exported policy (``marlguard export-policy``: FILE.onnx and its sidecar, any team's graph that
follows the sidecar contract) with onnxruntime, and looks at the last row of each window only: every
monitored agent's observation o_i,t and executed action a_i,t. Monitored agents are the environment's good
agents (deception's adversary is the opponent: never scored, never blamed). Per monitored agent i:

    sampled   u_i,t = sum_k pi_i(k | o_i,t) 1[pi_i(k | o_i,t) <= pi_i(a_i,t | o_i,t)]
              s_i,t = -log u_i,t                 (the conditional p-value: calibrated per state)
    soft      s_i,t = || a_i,t - min(1, g pi_i(. | o_i,t)) ||_1     (the sidecar's execution map, gain g)

and the score is max_i s_i,t (sampled: -log min_i u_i,t), the blamed agent argmax_i s_i,t (argmin_i u_i,t;
the first monitored agent among equals). Under sampled execution a_i,t is the one-hot e_k and
pi_i(a_i,t | o) = pi_i(k | o), k = argmax a_i,t. Nothing is learnt: ``fit`` loads and checks the policy.

On disk the graph's bytes go into ``arrays.npz`` (uint8) and its sidecar into ``policy.json``; loading
checks them against each other (sha256) and against the environment, as reading FILE.onnx does.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from marlguard.detector.features import feature_size
from marlguard.detector.models.base import Detector
from marlguard.detector.models.blame import blame
from marlguard.detector.models.p_values import surprisal
from marlguard.detector.models.params import OneOf
from marlguard.detector.models.policy_file import PolicyFile, load_policy_file, policy_from_bytes
from marlguard.streams.artifacts import read_json, write_json
from marlguard.streams.envspec import ACTION_DIM
from marlguard.streams.errors import UsageError

POLICY_JSON = "policy.json"
EXECUTIONS = ("sampled", "soft")


@dataclass(frozen=True)
class PolicyPath:
    """A path to an exported policy graph: a string ending in ``.onnx`` (its sidecar is FILE.json)."""

    def problem(self, value) -> str | None:
        return None if isinstance(value, str) and value.endswith(".onnx") else "must name an exported FILE.onnx"

    def invalid(self):
        return ""


@dataclass(frozen=True)
class TeamId:
    """"" (any team) or a team id, the 64 hex digits of the sha256 of its team.pt."""

    def problem(self, value) -> str | None:
        ok = isinstance(value, str) and (value == "" or re.fullmatch(r"[0-9a-f]{64}", value))
        return None if ok else "must be empty (any team) or a team id (64 hex digits)"

    def invalid(self):
        return "not a team id"


class PolicyCheck(Detector):
    name = "policy_check"
    attributes_agent = True
    per_agent_scores = True
    needs_policy = True
    param_rules = {"policy": PolicyPath(), "execution": OneOf(EXECUTIONS), "team_id": TeamId()}

    def __init__(self, env: str = "spread", window: int = 4, seed: int = 0, policy: str = "",
                 execution: str = "sampled", team_id: str = ""):
        super().__init__(env, window, seed)
        self.policy, self.execution, self.team_id = policy, execution, team_id

    # -- the policy ------------------------------------------------------------------------------------
    def _use(self, policy: PolicyFile) -> None:
        """Keeps ``policy`` when it exports every monitored agent (UsageError naming both lists otherwise)."""
        good = [self.spec_.agents[i] for i in self.spec_.good_agents]
        missing = [a for a in good if a not in policy.names]
        if missing:
            raise UsageError(f"policy file {policy.path} exports {', '.join(policy.names)}; {self.name} monitors "
                             f"{self.env}'s good agents {', '.join(good)} (missing {', '.join(missing)})")
        self.policy_ = policy
        self.monitored_ = np.array(self.spec_.good_agents, np.int64)
        self.columns_ = [policy.names.index(a) for a in good]

    def _fit(self, x, mask, y, clean) -> None:
        self._check_features(x)
        if not Path(self.policy).is_file():
            raise UsageError(f"{self.name}: parameter policy={self.policy!r}: no such file")
        self._use(load_policy_file(self.policy, self.team_id or None, self.env))

    def _check_features(self, x: np.ndarray) -> None:
        want = feature_size(self.spec_)
        if x.ndim != 3 or x.shape[-1] != want:
            raise UsageError(f"{self.name} needs every agent's observation and executed action ({want} features a "
                             f"step in {self.env}); the windows have {x.shape[-1] if x.ndim else 0}")

    # -- scores ----------------------------------------------------------------------------------------
    def agent_scores(self, x: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        """(R, n monitored) s_i,t of the module docstring, from the last row of each window (``mask`` unused:
        the last row is always present)."""
        self._check_fitted()
        self._check_features(x)
        row = np.asarray(x[:, -1], np.float32)
        offsets = np.concatenate([[0], np.cumsum(self.spec_.obs_sizes)])
        obs = {self.spec_.agents[i]: row[:, offsets[i]:offsets[i + 1]] for i in self.monitored_}
        acts = row[:, offsets[-1]:].reshape(len(row), self.spec_.n_agents, ACTION_DIM)[:, self.monitored_]
        log_pi = self.policy_.log_pi(obs)[:, self.columns_]
        if self.execution == "soft":
            executed = np.clip(np.minimum(1.0, self.policy_.action_gain * np.exp(log_pi.astype(np.float64))), 0.0, 1.0)
            return np.abs(acts.astype(np.float64) - executed.astype(np.float32)).sum(axis=-1)
        return surprisal(log_pi, acts)

    def _score(self, x, mask) -> np.ndarray:
        return self.agent_scores(x).max(axis=1)

    def score_and_attribute(self, x, mask) -> tuple[np.ndarray, np.ndarray]:
        self._check_fitted()
        if len(x) == 0:
            return np.zeros(0), np.zeros(0, np.int64)
        s = self.agent_scores(np.asarray(x, np.float32))
        return s.max(axis=1), blame(s, self.monitored_)

    # -- persistence -----------------------------------------------------------------------------------
    def _arrays(self) -> dict[str, np.ndarray]:
        return {"policy_onnx": np.frombuffer(self.policy_.graph_bytes, np.uint8)}

    def _save_files(self, folder: Path) -> None:
        write_json(folder / POLICY_JSON, self.policy_.meta, indent=1)

    def _restore(self, arrays, folder: Path) -> None:
        meta = read_json(folder / POLICY_JSON, "policy sidecar")
        saved = folder / "policy.onnx"  # names the pair in errors; the bytes are the npz's
        self._use(policy_from_bytes(saved, meta, arrays["policy_onnx"].tobytes(), self.team_id or None, self.env))
