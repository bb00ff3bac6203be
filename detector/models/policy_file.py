"""The policy of a team the defender owns, read from an exported ONNX graph and its JSON sidecar.

``marlguard export-policy`` writes FILE.onnx (one input ``obs_<agent>`` (batch, obs_i) and one output
``log_pi_<agent>`` (batch, 5) per exported agent) and FILE.json (env, agents, primitive order, temperature,
execution map, team id, the sha256 of FILE.onnx). For every exported agent i
    log pi(a | o_i) = log_softmax(mu(o_i) / T)        over (no-op, -x, +x, -y, +y)
and the executed action is min(1, action_gain * pi) (the sidecar's execution map). This reads the pair with
onnxruntime, so a deployed defense needs neither the generator's code nor torch.

Loading checks, each failure one :class:`PolicyFileError` line naming the file: the sidecar exists, is JSON of
the right format with every field the graph needs, and agrees with the environment's spec; the graph's bytes
have the sidecar's sha256 (the bytes checked are the bytes loaded); the graph's inputs and outputs are the
sidecar's; and, when the caller knows them, the team id and the environment are the expected ones.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from marlguard.streams.artifacts import POLICY_FILE_FORMAT, read_bytes, read_json, sha256_bytes
from marlguard.streams.envspec import ACTION_DIM, ROLE_NAMES, env_spec
from marlguard.streams.errors import ArtifactError, UsageError

FORMAT = POLICY_FILE_FORMAT


class PolicyFileError(ArtifactError):
    """An exported policy that cannot be used; the message names the file and what does not match."""


@dataclass(frozen=True)
class PolicyAgent:
    """One exported agent: its name and index in the environment, role, observation size, graph names."""

    name: str
    index: int
    role: str
    obs_size: int
    input: str
    output: str


def sidecar_path(onnx_path: str | Path) -> Path:
    """FILE.json beside FILE.onnx."""
    return Path(onnx_path).with_suffix(".json")


def _parse_agent(entry: dict) -> PolicyAgent:
    return PolicyAgent(str(entry["name"]), int(entry["index"]), str(entry["role"]), int(entry["obs_size"]),
                       str(entry["input"]), str(entry["output"]))


def _check_against_spec(meta: dict, agents: list[PolicyAgent]) -> None:
    """The sidecar's agents are the environment's (name at index, role, observation size); raises ValueError."""
    spec = env_spec(meta["env"])
    if not agents:
        raise ValueError("no agents")
    for a in agents:
        if not 0 <= a.index < spec.n_agents or spec.agents[a.index] != a.name:
            raise ValueError(f"agent {a.name!r} at index {a.index} is not one of {meta['env']}'s {spec.agents}")
        if (a.role, a.obs_size) != (ROLE_NAMES[spec.roles[a.index]], spec.obs_sizes[a.index]):
            raise ValueError(f"agent {a.name!r} is {a.role} with {a.obs_size} observations, {meta['env']} says "
                             f"{ROLE_NAMES[spec.roles[a.index]]} with {spec.obs_sizes[a.index]}")


def read_sidecar(path: Path) -> tuple[dict, list[PolicyAgent]]:
    """The sidecar of ``path`` (FILE.onnx) and its agents, or a one-line PolicyFileError naming it."""
    side = sidecar_path(path)
    return parse_sidecar(side, read_json(side, "policy sidecar", PolicyFileError))


def parse_sidecar(side: Path, meta) -> tuple[dict, list[PolicyAgent]]:
    """A sidecar's content (read from ``side``) checked, and its agents; a one-line PolicyFileError naming it."""
    try:
        if not isinstance(meta, dict) or meta.get("format") != FORMAT:
            found = meta.get("format") if isinstance(meta, dict) else type(meta).__name__
            raise ValueError(f"format {found!r}, expected {FORMAT!r}")
        agents = [_parse_agent(e) for e in meta["agents"]]
        _check_against_spec(meta, agents)
        if not all(isinstance(v, int | float) for v in (meta["temperature"], meta["execution"]["action_gain"])):
            raise ValueError("temperature and execution.action_gain must be numbers")
        if not isinstance(meta["onnx_sha256"], str) or not isinstance(meta["team_id"], str):
            raise ValueError("onnx_sha256 and team_id must be strings")
    except (KeyError, TypeError, ValueError, AttributeError) as e:
        what = f"missing field {e}" if isinstance(e, KeyError) else str(e)
        raise PolicyFileError(f"malformed policy sidecar {side}: {what}") from None
    return meta, agents


def _session(path: Path, data: bytes):
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = options.inter_op_num_threads = 1  # one thread, as every marlguard process
    options.add_session_config_entry("session.intra_op.allow_spinning", "0")  # no busy-wait beside
    options.add_session_config_entry("session.inter_op.allow_spinning", "0")  # other processes
    options.log_severity_level = 3  # errors only: a bad graph is reported below, once
    try:
        return ort.InferenceSession(data, options, providers=["CPUExecutionProvider"])
    except Exception as e:  # noqa: BLE001 - whatever the runtime rejects is an unusable graph
        raise PolicyFileError(f"cannot load policy graph {path}: {type(e).__name__}: {e}".replace("\n", " ")) from None


def _check_graph(path: Path, session, agents: list[PolicyAgent]) -> None:
    inputs = {i.name: i.shape for i in session.get_inputs()}
    outputs = {o.name for o in session.get_outputs()}
    want = {a.input: a.obs_size for a in agents}
    if set(inputs) != set(want) or outputs != {a.output for a in agents}:
        raise PolicyFileError(f"policy graph {path} has inputs {sorted(inputs)} and outputs {sorted(outputs)}, "
                              f"its sidecar names {sorted(want)} and {sorted(a.output for a in agents)}")
    wrong = [n for n, shape in inputs.items() if len(shape) != 2 or shape[1] != want[n]]
    if wrong:
        raise PolicyFileError(f"policy graph {path}: inputs {wrong} do not take the sidecar's observation sizes")


class PolicyFile:
    """An exported team policy: ``log_pi(observations)`` -> (B, n_agents exported, 5) float32."""

    def __init__(self, path: Path, meta: dict, agents: list[PolicyAgent], session, graph_bytes: bytes = b""):
        self.path, self.meta, self.agents, self._session = path, meta, agents, session
        self.graph_bytes = graph_bytes  # the checked bytes the session was built from
        self.env: str = meta["env"]
        self.team_id: str = meta["team_id"]
        self.temperature = float(meta["temperature"])
        self.action_gain = float(meta["execution"]["action_gain"])

    def __reduce__(self):
        """Copied or pickled as its checked bytes and sidecar: the runtime's session is rebuilt from them."""
        return policy_from_bytes, (self.path, self.meta, self.graph_bytes)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.agents)

    def _feeds(self, observations) -> dict[str, np.ndarray]:
        """Graph inputs from a mapping by agent name, a sequence over the exported agents, or a sequence over
        every agent of the environment (as the stream gives them)."""
        if isinstance(observations, Mapping):
            missing = [a.name for a in self.agents if a.name not in observations]
            if missing:
                raise UsageError(f"no observations for {', '.join(missing)} ({self.path})")
            picked = [observations[a.name] for a in self.agents]
        elif isinstance(observations, Sequence) and len(observations) == env_spec(self.env).n_agents:
            picked = [observations[a.index] for a in self.agents]
        elif isinstance(observations, Sequence) and len(observations) == len(self.agents):
            picked = list(observations)
        else:
            raise UsageError(f"observations for {self.path}: a mapping by agent name, or one array per exported "
                             f"agent ({len(self.agents)}) or per agent of {self.env}")
        feeds = {}
        for a, o in zip(self.agents, picked, strict=True):
            x = np.asarray(o, dtype=np.float32)
            x = x.reshape(1, -1) if x.ndim == 1 else x
            if x.ndim != 2 or x.shape[1] != a.obs_size:
                raise UsageError(f"{a.name}'s observations have shape {np.shape(o)}, expected (batch, {a.obs_size})")
            feeds[a.input] = np.ascontiguousarray(x)
        return feeds

    def log_pi(self, observations) -> np.ndarray:
        """(B, n, 5) float32 log pi(a | o_i) of the exported agents, in ``self.agents``' order."""
        out = self._session.run([a.output for a in self.agents], self._feeds(observations))
        return np.stack(out, axis=1).reshape(-1, len(self.agents), ACTION_DIM)

    def executed(self, observations) -> np.ndarray:
        """(B, n, 5) float32 executed actions min(1, action_gain * pi), the sidecar's execution map."""
        p = np.exp(self.log_pi(observations).astype(np.float64))
        return np.clip(np.minimum(1.0, self.action_gain * p), 0.0, 1.0).astype(np.float32)


def load_policy_file(path: str | Path, team_id: str | None = None, env: str | None = None) -> PolicyFile:
    """FILE.onnx and its sidecar FILE.json, checked (module docstring); ``team_id`` / ``env`` when given must
    be the sidecar's."""
    path = Path(path)
    meta, agents = read_sidecar(path)
    _check_expected(path, meta, team_id, env)
    data = read_bytes(path, "policy graph", PolicyFileError, sha256=meta["onnx_sha256"])
    return _open(path, meta, agents, data)


def policy_from_bytes(path: str | Path, meta, data: bytes, team_id: str | None = None,
                      env: str | None = None) -> PolicyFile:
    """The same checks as :func:`load_policy_file` on a graph's bytes and its sidecar's content held
    elsewhere (e.g. inside a saved detector); ``path`` names them in errors."""
    path = Path(path)
    meta, agents = parse_sidecar(sidecar_path(path), meta)
    _check_expected(path, meta, team_id, env)
    if (digest := sha256_bytes(data)) != meta["onnx_sha256"]:
        raise PolicyFileError(f"policy graph {path}: sha256 {digest[:16]}... is not its sidecar's "
                              f"{meta['onnx_sha256'][:16]}...")
    return _open(path, meta, agents, data)


def _check_expected(path: Path, meta: dict, team_id: str | None, env: str | None) -> None:
    if env is not None and meta["env"] != env:
        raise PolicyFileError(f"policy file {path} is for env {meta['env']!r}, not {env!r}")
    if team_id is not None and meta["team_id"] != team_id:
        raise PolicyFileError(f"policy file {path} is of team {meta['team_id'][:16]}..., not {team_id[:16]}...")


def _open(path: Path, meta: dict, agents: list[PolicyAgent], data: bytes) -> PolicyFile:
    session = _session(path, data)
    _check_graph(path, session, agents)
    return PolicyFile(path, meta, agents, session, data)
