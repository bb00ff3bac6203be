"""A team's policy as one ONNX graph with a JSON sidecar, for a defender who owns the team but not our code.

Every exported agent i (actor group g, temperature T, e_k the one-hot id of i's position k in a group whose
actor was trained with ids) gets one input ``obs_<name>`` (batch, obs_i) and one output ``log_pi_<name>``
(batch, 5), the batch dimension dynamic:
    log pi(a | o_i) = log_softmax(mu_g([o_i, e_k]) / T)        over (no-op, -x, +x, -y, +y)
where mu_g is the group's MLP (Linear, ReLU, ..., Linear). The id enters the first layer only, so it is
folded into that layer's bias: W [o; e_k] + b = W_o o + (b + W_e[:, k]). Members of a shared actor share
every other weight, and every initializer of the first layer except that bias.
Exported: the good agents; with ``with_adversary`` the environment's adversaries as well (deception's
adversary_0, a member of the team). The executed action is not in the graph: the sidecar states the map,
executed = min(1, action_gain * pi) (action_gain 1: pi itself, "soft").

The graph is built node by node with ``onnx.helper`` rather than traced by ``torch.onnx.export``: the actors
are plain MLPs, so nothing is lost, while the exporter's default (dynamo) needs onnxscript, its legacy path is
deprecated and slower, and the built graph is a pure function of the weights (same team, same bytes).

The sidecar ``FILE.json`` beside ``FILE.onnx`` records the environment, the agents (name, index, role, group,
observation size, input and output names), the primitive order, the temperature, the execution map, the
opset, the team id (sha256 of team.pt), the sha256 of the ONNX file, the exporter and provenance. Both files
are written atomically, the graph first. The detector reads them with ``detector/models/policy_file.py``.
"""

from __future__ import annotations

import logging
from importlib import metadata
from pathlib import Path

import numpy as np

from marlguard.generator.maddpg.team import Team
from marlguard.streams.artifacts import (
    POLICY_FILE_FORMAT,
    sha256_bytes,
    with_provenance,
    write_bytes,
    write_json,
)
from marlguard.streams.envspec import ACTION_DIM, ACTION_NAMES, ROLE_NAMES
from marlguard.streams.errors import UsageError

logger = logging.getLogger(__name__)

FORMAT = POLICY_FILE_FORMAT
OPSET = 17  # LogSoftmax over the last axis and Gemm as they are since opset 13; read by any recent runtime
IR_VERSION = 8  # the IR of opset 17, so older runtimes load the file too
PRIMITIVES = ("no-op", "-x", "+x", "-y", "+y")  # the meaning of ACTION_NAMES, in the output's order
PRODUCER = "marlguard"


def input_name(agent: str) -> str:
    return f"obs_{agent}"


def output_name(agent: str) -> str:
    return f"log_pi_{agent}"


def exported_agents(team: Team, with_adversary: bool = False) -> tuple[int, ...]:
    """Indices of the agents exported: the good ones, and the adversaries too with ``with_adversary``."""
    if with_adversary and not team.spec.adversaries:
        raise UsageError(f"{team.env} has no adversary to export (its agents are all good)")
    return tuple(i for i in range(team.n_agents) if with_adversary or i in team.spec.good_agents)


def _linear_layers(actor) -> list[tuple[np.ndarray, np.ndarray]]:
    """(W, b) of every Linear of the actor's MLP in order, float32, W as torch keeps it (out, in)."""
    return [(m.weight.detach().cpu().numpy().astype(np.float32), m.bias.detach().cpu().numpy().astype(np.float32))
            for m in actor.net if hasattr(m, "weight")]


def _group_initializers(g: int, members: tuple[int, ...], actor, names: tuple[str, ...]):
    """The group's initializers: shared weights and biases, and each member's own first bias when the actor
    takes an id. Returns (initializers, layer names [(W, b)] per member)."""
    from onnx import numpy_helper

    layers = _linear_layers(actor)
    inits, shared = [], []
    for j, (w, b) in enumerate(layers):
        w_used = w[:, : actor.obs_size] if j == 0 else w  # the id columns are folded into the first bias
        inits.append(numpy_helper.from_array(np.ascontiguousarray(w_used), f"g{g}_l{j}_w"))
        inits.append(numpy_helper.from_array(b, f"g{g}_l{j}_b"))
        shared.append((f"g{g}_l{j}_w", f"g{g}_l{j}_b"))
    per_member = {}
    for k, i in enumerate(members):
        layer_names = list(shared)
        if actor.n_ids:
            w0, b0 = layers[0]
            bias = (b0 + w0[:, actor.obs_size + k]).astype(np.float32)
            inits.append(numpy_helper.from_array(bias, f"g{g}_l0_b_{names[i]}"))
            layer_names[0] = (shared[0][0], f"g{g}_l0_b_{names[i]}")
        per_member[i] = layer_names
    return inits, per_member


def _agent_nodes(agent: str, layer_names: list[tuple[str, str]]) -> list:
    """Gemm (+ ReLU between) over the layers, / T, log_softmax: obs_<agent> -> log_pi_<agent>."""
    from onnx import helper

    nodes, x = [], input_name(agent)
    for j, (w, b) in enumerate(layer_names):
        y = f"{agent}_z{j}"
        nodes.append(helper.make_node("Gemm", [x, w, b], [y], name=f"{agent}_gemm{j}", transB=1))
        x = y
        if j < len(layer_names) - 1:
            nodes.append(helper.make_node("Relu", [x], [f"{agent}_h{j}"], name=f"{agent}_relu{j}"))
            x = f"{agent}_h{j}"
    nodes.append(helper.make_node("Div", [x, "temperature"], [f"{agent}_scaled"], name=f"{agent}_div"))
    nodes.append(helper.make_node("LogSoftmax", [f"{agent}_scaled"], [output_name(agent)], name=f"{agent}_logsoftmax",
                                  axis=-1))
    return nodes


def policy_graph(team: Team, agents: tuple[int, ...]):
    """The onnx ModelProto of ``agents``' log pi, checked by onnx's checker."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    names = team.spec.agents
    inits = [numpy_helper.from_array(np.array(team.temperature, dtype=np.float32), "temperature")]
    nodes, inputs, outputs = [], [], []
    for g, (members, actor) in enumerate(team.groups):
        chosen = [i for i in members if i in agents]
        if not chosen:
            continue
        group_inits, per_member = _group_initializers(g, members, actor, names)
        used = {n for i in chosen for pair in per_member[i] for n in pair}
        inits += [t for t in group_inits if t.name in used]
        for i in chosen:
            nodes += _agent_nodes(names[i], per_member[i])
    for i in agents:
        inputs.append(helper.make_tensor_value_info(input_name(names[i]), TensorProto.FLOAT, ["batch", team.obs_sizes[i]]))
        outputs.append(helper.make_tensor_value_info(output_name(names[i]), TensorProto.FLOAT, ["batch", ACTION_DIM]))
    graph = helper.make_graph(nodes, f"{team.env}_policy", inputs, outputs, initializer=inits)
    model = helper.make_model(graph, producer_name=PRODUCER, producer_version=FORMAT, ir_version=IR_VERSION,
                              opset_imports=[helper.make_opsetid("", OPSET)])
    model.doc_string = "log pi(a|o_i) = log_softmax(mu_g(o_i) / T) over (no-op, -x, +x, -y, +y)"
    onnx.checker.check_model(model, full_check=True)
    return model


def _agent_entries(team: Team, agents: tuple[int, ...]) -> list[dict]:
    group_of = {i: g for g, (members, _) in enumerate(team.groups) for i in members}
    return [{"name": team.spec.agents[i], "index": i, "role": ROLE_NAMES[team.spec.roles[i]],
             "obs_size": team.obs_sizes[i], "group": group_of[i], "input": input_name(team.spec.agents[i]),
             "output": output_name(team.spec.agents[i])} for i in agents]


def sidecar(team: Team, agents: tuple[int, ...], onnx_file: str, onnx_sha256: str, command: str | None) -> dict:
    """What the sidecar FILE.json says about FILE.onnx (see the module docstring)."""
    out = {
        "format": FORMAT, "env": team.env, "n_agents": team.n_agents,
        "agents": _agent_entries(team, agents),
        "primitives": list(PRIMITIVES), "action_names": list(ACTION_NAMES),
        "output": "log pi(a|o) = log_softmax(mu(o) / T), float32 (batch, 5) per agent",
        "temperature": team.temperature,
        "execution": {"mode": team.execution, "action_gain": team.action_gain,
                      "executed": "min(1, action_gain * pi)"},
        "opset": OPSET, "ir_version": IR_VERSION, "batch": "dynamic",
        "team_id": team.team_id, "onnx_file": onnx_file, "onnx_sha256": onnx_sha256,
        "exporter": {"name": "onnx.helper", "onnx": metadata.version("onnx")},
    }
    if command:
        out["command"] = command
    return with_provenance(out)


def sidecar_path(onnx_path: str | Path) -> Path:
    """FILE.json beside FILE.onnx."""
    return Path(onnx_path).with_suffix(".json")


def export_policy(team: Team, out: str | Path, with_adversary: bool = False, command: str | None = None) -> dict:
    """Write ``out`` (FILE.onnx) and its sidecar FILE.json for ``team``'s exported agents; returns the sidecar."""
    out = Path(out)
    if out.suffix != ".onnx":
        raise UsageError(f"policy file {out} must end in .onnx (its sidecar is the same name with .json)")
    if not team.team_id:
        raise UsageError("the team has no id (the sha256 of its team.pt): save it and load it from disk first")
    agents = exported_agents(team, with_adversary)
    data = policy_graph(team, agents).SerializeToString(deterministic=True)
    write_bytes(out, data)
    meta = sidecar(team, agents, out.name, sha256_bytes(data), command)
    write_json(sidecar_path(out), meta, indent=2)
    logger.debug("exported %s of team %s to %s", ", ".join(a["name"] for a in meta["agents"]), team.team_id[:16], out)
    return meta
