"""``likelihood``: the black-box counterpart of ``policy_check`` (issue 14): it learns each monitored agent's
action distribution from clean logs only (no team artifact, no attack data) and scores how likely the
executed action was under it, as the white-box reference does with the team's own policy.

Monitored agents M are the environment's good agents (deception's adversary is the opponent: never scored,
never blamed). One network is shared by them: an MLP (``layers`` hidden layers of ``hidden`` units, ReLU)
whose input is agent i's own observation, standardised per agent and zero-padded to the largest monitored
observation, and the one-hot of i's place in M; ``context="window"`` gives it the window's W observations of
i (masked) and the mask instead of o_i,t alone. Its softmax is q_i(. | context), learnt by cross-entropy
against the normalised executed vector abar_i,t = a_i,t / sum_k a_i,t(k) on clean rows:

    loss = - mean_{t, i in M} sum_k abar_i,t(k) log q_i(k | context_i,t).

Per monitored agent i, under the execution mode read from the clean training actions (``execution="auto"``:
sampled when every one of them is one-hot):

    sampled   u_i,t = sum_k q_i(k) 1[q_i(k) <= q_i(a_i,t)],   s_i,t = -log u_i,t   (a_i,t = e_k executed)
    soft      s_i,t = || abar_i,t - q_i ||_1   (q is the learnt expected execution, normalised: the soft
              analogue of the reference's L1 residual of the execution map, which needs the team's gain)

Calibrated per agent (``agent_calibration``) on a held-out fraction of the clean rows (never used to fit q):
with S_i the sorted held-out s_i values (K of them, evenly spaced order statistics, at most
CALIBRATION_POINTS),

    c_i,t = -log((1 + #{s in S_i : s >= s_i,t}) / (K + 1)) + eps s_i,t     (eps = 1e-3 keeps the order of s
                                                                              within one bin and beyond S_i)

the empirical clean tail probability of agent i's own score (without calibration c_i,t = s_i,t). The score
is max_i c_i,t, the blamed agent argmax_i c_i,t (nobody among equals: detector/models/blame.py). With q = pi
(and no calibration) the sampled score is the reference R_t = -log min_i u_i,t.

Inference (``engine``): the network's forward pass runs on onnxruntime, built at load time from the same
weights (detector/models/onnx_mlp.py), log q = z - LSE(z) of its float32 logits z taken in float64 as torch's
log_softmax of the double logits; ``engine = "torch"`` is the reference path (the network itself). The
two differ by float32 rounding, which c_i,t's step at a table entry would turn into a jump of a whole
bin: agent-rows where it could (s > 0 within GUARD (1 + s) of an entry of S_i; sampled: another primitive's
log q within GUARD of the executed one's, which a rounding counts in u or not) are rescored by the reference, so that c matches it to
eps |ds| (the calibration fit uses the reference too). ``precision = "int8"`` (opt-in, set on an instance;
never a default) runs the network dynamically quantised to int8 (onnx_mlp.py) and rescores nothing: its c are
an approximation of the model's, not its scores.

On disk: the network's state dict (``weights.pt``), the per-agent standardisation, the calibration tables
and the execution mode read at fit in ``arrays.npz``.
"""

from __future__ import annotations

from pathlib import Path
from typing import ClassVar

import numpy as np
import torch
from torch import nn

from marlguard.detector.models.base import Detector, ModelLoadError
from marlguard.detector.models.blame import blame
from marlguard.detector.models.onnx_mlp import OnnxMLP
from marlguard.detector.models.p_values import surprisal, surprisal_from_logits
from marlguard.detector.models.params import Interval, OneOf, positive_int, positive_real
from marlguard.streams.envspec import ACTION_DIM
from marlguard.streams.errors import UsageError

CONTEXTS = ("current", "window")
EXECUTIONS = ("auto", "sampled", "soft")
ENGINES = ("onnxruntime", "torch")
CALIBRATION_POINTS = 4096  # at most this many sorted clean scores per agent are kept
TIE_BREAK = 1e-3  # eps of the calibrated score
EPS = 1e-12
GUARD = 1e-5  # the fast path's band of doubt around a calibration step (about 7x its largest measured |ds| / (1 + s))


def _mlp(n_in: int, hidden: int, layers: int) -> nn.Module:
    parts, width = [], n_in
    for _ in range(layers):
        parts += [nn.Linear(width, hidden), nn.ReLU()]
        width = hidden
    return nn.Sequential(*parts, nn.Linear(width, ACTION_DIM))


def tail_scores(table: np.ndarray, s: np.ndarray) -> np.ndarray:
    """(R, M) c_i of the module docstring from the sorted per-agent ``table`` (M, K) and scores ``s`` (R, M)."""
    k = table.shape[1]
    out = np.empty_like(s)
    for j in range(table.shape[0]):
        at_least = k - np.searchsorted(table[j], s[:, j], side="left")
        out[:, j] = -np.log((1.0 + at_least) / (k + 1.0))
    return out + TIE_BREAK * s


def near_steps(table: np.ndarray, s: np.ndarray, band: np.ndarray) -> np.ndarray:
    """(R, M) bool: s_i within ``band`` of an entry of agent i's sorted ``table`` (M, K)."""
    out = np.zeros(s.shape, bool)
    last = table.shape[1] - 1
    for j in range(table.shape[0]):
        k = np.searchsorted(table[j], s[:, j])
        below, above = table[j][np.maximum(k - 1, 0)], table[j][np.minimum(k, last)]
        out[:, j] = np.minimum(np.abs(s[:, j] - below), np.abs(above - s[:, j])) <= band[:, j]
    return out


class Likelihood(Detector):
    name = "likelihood"
    attributes_agent = True
    per_agent_scores = True
    sequential_rank = 2  # per-agent calibrated surprisals: the per-agent CUSUM's input (agent_sequential.py)
    has_epochs = True
    has_hidden = True
    param_rules = {"hidden": positive_int(), "epochs": positive_int(), "batch": positive_int(), "lr": positive_real(),
                   "layers": positive_int(), "context": OneOf(CONTEXTS), "execution": OneOf(EXECUTIONS),
                   "agent_calibration": OneOf((True, False)),
                   "calibration_fraction": Interval(float, 0.0, 0.5, open_low=True)}
    score_batch = 16384
    engine: ClassVar[str] = "onnxruntime"  # log_q's forward pass: one of ENGINES (set on an instance to compare)
    threads: ClassVar[int] = 1  # onnxruntime's intra-op threads (one, as every marlguard process)
    precision: ClassVar[str] = "float32"  # the onnxruntime network's: "int8" is an opt-in approximation (docstring)

    def __init__(self, env: str = "spread", window: int = 4, seed: int = 0, hidden: int = 256, epochs: int = 4,
                 batch: int = 1024, lr: float = 2e-3, layers: int = 3, context: str = "current",
                 execution: str = "auto", agent_calibration: bool = True, calibration_fraction: float = 0.1):
        super().__init__(env, window, seed)
        self.hidden, self.epochs, self.batch, self.lr, self.layers = hidden, epochs, batch, lr, layers
        self.context, self.execution = context, execution
        self.agent_calibration, self.calibration_fraction = agent_calibration, calibration_fraction

    @classmethod
    def _test_params(cls) -> dict:
        return {"hidden": 32, "epochs": 8, "batch": 256, "layers": 2}

    # -- inputs ----------------------------------------------------------------------------------------
    def _layout(self) -> None:
        spec = self.spec_
        self.monitored_ = np.array(spec.good_agents, np.int64)
        self.offsets_ = np.concatenate([[0], np.cumsum(spec.obs_sizes)]).astype(np.int64)
        self.obs_width_ = int(max(spec.obs_sizes[i] for i in self.monitored_))

    @property
    def steps_read(self) -> int:
        return 1 if self.context == "current" else self.window

    @property
    def n_inputs(self) -> int:
        per_step = self.obs_width_ if self.context == "current" else self.window * (self.obs_width_ + 1)
        return per_step + len(self.monitored_)

    def _observations(self, x: np.ndarray) -> np.ndarray:
        """(R, M, W', obs_width) each monitored agent's observations (W' = 1 for the current one), padded."""
        rows = x[:, -1:] if self.context == "current" else x
        out = np.zeros((len(x), len(self.monitored_), rows.shape[1], self.obs_width_), np.float32)
        for j, i in enumerate(self.monitored_):
            lo, hi = self.offsets_[i], self.offsets_[i + 1]
            out[:, j, :, : hi - lo] = rows[..., lo:hi]
        return out

    def _inputs(self, x: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """(R * M, n_inputs) the network's input of every (row, monitored agent), row-major."""
        obs = (self._observations(x) - self.mean_[:, None]) / self.std_[:, None]
        r, m = obs.shape[:2]
        if self.context == "current":
            parts = [obs[:, :, 0]]
        else:
            keep = mask[:, None, :, None].astype(np.float32)
            parts = [(obs * keep).reshape(r, m, -1), np.broadcast_to(mask[:, None, :], (r, m, mask.shape[1]))]
        parts.append(np.broadcast_to(np.eye(m, dtype=np.float32), (r, m, m)))
        return np.concatenate(parts, axis=-1).reshape(r * m, -1).astype(np.float32)

    def _actions(self, x: np.ndarray) -> np.ndarray:
        """(R, M, 5) each monitored agent's executed vector at t."""
        acts = x[:, -1, self.offsets_[-1]:].reshape(len(x), self.spec_.n_agents, ACTION_DIM)
        return np.asarray(acts[:, self.monitored_], np.float64)

    # -- fit -------------------------------------------------------------------------------------------
    def _read_execution(self, actions: np.ndarray) -> str:
        if self.execution != "auto":
            return self.execution
        one_hot = np.isin(actions, (0.0, 1.0)).all() and np.allclose(actions.sum(axis=-1), 1.0)
        return "sampled" if one_hot else "soft"

    def _fit(self, x, mask, y, clean) -> None:
        x, mask = x[clean], mask[clean]
        if len(x) < 2:
            raise UsageError(f"{self.name} learns from clean rows: the training data has {len(x)}")
        self._layout()
        rng = np.random.default_rng(self.seed)
        held = rng.random(len(x)) < self.calibration_fraction
        if held.all() or not held.any():
            held = np.arange(len(x)) == 0
        self.mean_, self.std_ = self._standardisation(self._observations(x[~held]), mask[~held])
        actions = self._actions(x)
        self.execution_ = self._read_execution(actions[~held])
        share = actions / np.maximum(actions.sum(axis=-1, keepdims=True), EPS)
        self._train(self._inputs(x[~held], mask[~held]), share[~held].reshape(-1, ACTION_DIM))
        self.table_ = self._table(self._reference_raw(x[held], mask[held]))

    def _standardisation(self, obs: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(M, obs_width) mean and std of each monitored agent's observations over the steps present."""
        present = mask[:, -obs.shape[2]:] > 0
        rows = [obs[:, j][present] for j in range(obs.shape[1])]
        mean = np.stack([r.mean(axis=0) for r in rows]).astype(np.float32)
        std = np.stack([np.maximum(r.std(axis=0), 1e-6) for r in rows]).astype(np.float32)
        return mean, std

    def _train(self, inputs: np.ndarray, target: np.ndarray) -> None:
        torch.manual_seed(self.seed)
        self.net_ = _mlp(self.n_inputs, self.hidden, self.layers)
        opt = torch.optim.Adam(self.net_.parameters(), lr=self.lr)
        rng = np.random.default_rng(self.seed)
        x, t = torch.from_numpy(inputs), torch.from_numpy(target.astype(np.float32))
        self.net_.train()
        for _ in range(self.epochs):
            for rows in np.array_split(rng.permutation(len(x)), max(1, len(x) // self.batch)):
                idx = torch.from_numpy(rows)
                loss = -(t[idx] * torch.log_softmax(self.net_(x[idx]), -1)).sum(-1).mean()
                opt.zero_grad()
                loss.backward()
                opt.step()
        self.net_.eval()
        self.onnx_ = None

    @staticmethod
    def _table(s: np.ndarray) -> np.ndarray:
        """(M, K) each agent's sorted held-out scores, at most CALIBRATION_POINTS evenly spaced order statistics."""
        s = np.sort(s, axis=0)
        pick = np.unique(np.linspace(0, len(s) - 1, min(len(s), CALIBRATION_POINTS)).round().astype(np.int64))
        return np.ascontiguousarray(s[pick].T)

    # -- scores ----------------------------------------------------------------------------------------
    def log_q(self, x: np.ndarray, mask: np.ndarray, engine: str | None = None) -> np.ndarray:
        """(R, M, 5) log q_i(. | context) of every monitored agent, on ``engine`` (default: the model's)."""
        self._check_fitted()
        engine = self.engine if engine is None else engine
        if engine not in ENGINES:
            raise UsageError(f"{self.name}: engine {engine!r}, expected one of {', '.join(ENGINES)}")
        inputs = self._inputs(np.asarray(x, np.float32), np.asarray(mask, np.float32))
        out = self._log_q_torch(inputs) if engine == "torch" else self._log_q_onnx(inputs)
        return out.reshape(len(x), len(self.monitored_), ACTION_DIM)

    @torch.no_grad()
    def _log_q_torch(self, inputs: np.ndarray) -> np.ndarray:
        """The reference: torch's log_softmax of the network's logits, in double."""
        inputs, step = torch.from_numpy(inputs), self.score_batch * len(self.monitored_)
        parts = [torch.log_softmax(self.net_(inputs[k:k + step]).double(), -1) for k in range(0, len(inputs), step)]
        return torch.cat(parts).numpy() if parts else np.zeros((0, ACTION_DIM))

    def _onnx(self) -> OnnxMLP:
        """The network on onnxruntime in the model's precision (built at first use)."""
        net = getattr(self, "onnx_", None)
        if net is None or net.precision != self.precision:
            self.onnx_ = net = OnnxMLP.from_sequential(self.net_, self.threads, self.precision)
        return net

    def _log_q_onnx(self, inputs: np.ndarray) -> np.ndarray:
        z = self._onnx().logits(inputs).astype(np.float64)
        top = z.max(axis=1, keepdims=True)
        return z - (top + np.log(np.exp(z - top).sum(axis=1, keepdims=True)))

    def raw_scores(self, x: np.ndarray, mask: np.ndarray, engine: str | None = None) -> np.ndarray:
        """(R, M) s_i,t of the module docstring (uncalibrated), on ``engine`` (default: the model's)."""
        return self._raw(self.log_q(x, mask, engine), self._actions(np.asarray(x, np.float32)))

    def _raw(self, log_q: np.ndarray, acts: np.ndarray) -> np.ndarray:
        if self.execution_ == "soft":
            share = acts / np.maximum(acts.sum(axis=-1, keepdims=True), EPS)
            return np.abs(share - np.exp(log_q)).sum(axis=-1)
        return surprisal(log_q, acts)

    def _reference_raw(self, x: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """s on the reference engine (the instance is left as it is: threads may score with it at once)."""
        return self.raw_scores(x, mask, "torch")

    def agent_scores(self, x: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """(R, M) c_i,t: calibrated per agent, or s_i,t without ``agent_calibration``."""
        if not self.agent_calibration or self.engine == "torch":
            s = self.raw_scores(x, mask)
            return tail_scores(self.table_, s) if self.agent_calibration else s
        x, mask = np.asarray(x, np.float32), np.asarray(mask, np.float32)
        s, doubt = self._fast_raw(x, mask)
        if doubt.any():
            s[doubt] = self._reference_raw(x[doubt], mask[doubt])
        return tail_scores(self.table_, s)

    def _fast_raw(self, x: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(R, M) s on onnxruntime, and (R,) the rows to rescore by the reference (none in int8)."""
        acts = self._actions(x)
        if self.execution_ == "soft":
            log_q = self.log_q(x, mask)
            s = self._raw(log_q, acts)
            doubt = self._in_doubt(s, log_q, acts)
        else:
            self._check_fitted()
            z = self._onnx().logits(self._inputs(x, mask))
            s, tie = surprisal_from_logits(z, acts.reshape(-1, ACTION_DIM), GUARD)
            s, tie = s.reshape(acts.shape[:2]), tie.reshape(acts.shape[:2])
            doubt = (near_steps(self.table_, s, GUARD * (1.0 + s)) & (s > 0)) | tie
        return s, doubt.any(axis=1) & (self.precision == "float32")

    def _in_doubt(self, s: np.ndarray, log_q: np.ndarray, acts: np.ndarray) -> np.ndarray:
        """(R, M) agent-rows whose calibrated score the fast path's rounding could move by a bin: s within
        GUARD (1 + s) of a table entry (s > 0: s = 0 is exact), or (sampled) another primitive's log q within
        GUARD of the executed one's (a rounding decides whether it counts in u)."""
        near = near_steps(self.table_, s, GUARD * (1.0 + s))
        if self.execution_ == "soft":
            return near
        lq_a = np.take_along_axis(log_q, acts.argmax(axis=-1)[..., None], axis=-1)
        return (near & (s > 0)) | ((np.abs(log_q - lq_a) <= GUARD).sum(axis=-1) > 1)

    def _score(self, x, mask) -> np.ndarray:
        return self.agent_scores(x, mask).max(axis=1)

    def score_and_attribute(self, x, mask) -> tuple[np.ndarray, np.ndarray]:
        self._check_fitted()
        if len(x) == 0:
            return np.zeros(0), np.zeros(0, np.int64)
        c = self.agent_scores(x, mask)
        return c.max(axis=1), blame(c, self.monitored_)

    # -- persistence -----------------------------------------------------------------------------------
    def _arrays(self) -> dict[str, np.ndarray]:
        return {"mean": self.mean_, "std": self.std_, "table": self.table_, "execution": np.array(self.execution_)}

    def _save_files(self, folder: Path) -> None:
        torch.save(self.net_.state_dict(), folder / "weights.pt")

    def _restore(self, arrays, folder: Path) -> None:
        self._layout()
        self.mean_, self.std_ = np.asarray(arrays["mean"], np.float32), np.asarray(arrays["std"], np.float32)
        self.table_ = np.asarray(arrays["table"], np.float64)
        self.execution_ = str(arrays["execution"])
        if self.execution_ not in EXECUTIONS[1:] or self.mean_.shape != (len(self.monitored_), self.obs_width_):
            raise ModelLoadError(f"{folder / 'arrays.npz'}: not a {self.name} model of {self.env}")
        self.net_ = _mlp(self.n_inputs, self.hidden, self.layers)
        state = torch.load(folder / "weights.pt", map_location="cpu", weights_only=True)
        want = self.net_.state_dict()
        if set(state) != set(want) or any(state[k].shape != want[k].shape for k in want):
            raise ModelLoadError(f"{folder / 'weights.pt'}: weights do not fit {self.name} (hidden {self.hidden}, "
                                 f"layers {self.layers}, context {self.context})")
        self.net_.load_state_dict(state)
        self.net_.eval()
        self.onnx_ = None
