"""Semantic checks shared by encoding and decoding: a record that passes is safe to hand to a model.

The same rules run on both sides, so a generator cannot emit what a detector would reject.
"""

from __future__ import annotations

import re

import numpy as np

from marlguard.streams.envspec import ACTION_DIM, ENVS, ENVS_BY_CODE, EnvSpec
from marlguard.streams.errors import CodecError
from marlguard.streams.records import (
    EXECUTIONS,
    NO_AGENT,
    SETTINGS,
    Alarm,
    Begin,
    End,
    Scores,
    Step,
    Truth,
    Verdict,
)

RUN_ID = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")
"""Run ids become key-expression chunks, so they are restricted to characters Zenoh keys allow."""
TEAM_ID = re.compile(r"^[0-9a-f]{64}$")
MAX_AGENTS = 16


def check_run(run: str, what: str) -> None:
    if not RUN_ID.match(run):
        raise CodecError("field", f"{what}.run {run!r} is not 1-64 characters of [A-Za-z0-9_.-]")


def spec_of(env: str, what: str) -> EnvSpec:
    spec = ENVS.get(env)
    if spec is None:
        raise CodecError("env", f"{what}.env {env!r} is not one of {', '.join(ENVS)}")
    return spec


def spec_by_code(code: int, what: str) -> EnvSpec:
    spec = ENVS_BY_CODE.get(code)
    if spec is None:
        raise CodecError("env", f"{what}.env code {code} is not a known environment")
    return spec


def check_step(rec: Step) -> None:
    """Every rule a step must satisfy (the encoder checks the same rules block by block)."""
    spec = check_step_shapes(rec)
    for name in ("actions", "rewards", "agent_pos", "landmark_pos"):
        _check_finite(getattr(rec, name), f"step.{name}")
    for i, o in enumerate(rec.obs):
        _check_finite(o, f"step.obs[{i}]")
    check_step_values(rec, spec)


def check_step_shapes(rec: Step) -> EnvSpec:
    """Run id, environment, agent count and every array's shape; returns the environment's spec."""
    check_run(rec.run, "step")
    spec = spec_of(rec.env, "step")
    n = spec.n_agents
    if len(rec.obs) != n:
        raise CodecError("agents", f"step has {len(rec.obs)} agents, {spec.name} has {n}")
    sizes = tuple(o.shape[0] for o in rec.obs)
    if sizes != spec.obs_sizes:
        raise CodecError("obs_size", f"step observation sizes {sizes}, {spec.name} expects {spec.obs_sizes}")
    _check_shape(rec.actions, (n, ACTION_DIM), "step.actions")
    _check_shape(rec.rewards, (n,), "step.rewards")
    _check_shape(rec.agent_pos, (n, 2), "step.agent_pos")
    _check_shape(rec.landmark_pos, (spec.n_landmarks, 2), "step.landmark_pos")
    return spec


def check_step_values(rec: Step, spec: EnvSpec) -> None:
    """The checks left once shapes and finiteness are known: action range and target."""
    if rec.actions.size and (rec.actions.min() < 0.0 or rec.actions.max() > 1.0):
        raise CodecError("action_range", f"step.actions outside [0, 1]: min {rec.actions.min()}, max {rec.actions.max()}")
    _check_target(rec.target, spec, "step")


def check_begin(rec: Begin) -> None:
    check_run(rec.run, "begin")
    spec = spec_of(rec.env, "begin")
    if tuple(rec.agents) != spec.agents:
        raise CodecError("agents", f"begin.agents {tuple(rec.agents)}, {spec.name} has {spec.agents}")
    if tuple(rec.roles) != spec.roles:
        raise CodecError("field", f"begin.roles {tuple(rec.roles)}, {spec.name} has {spec.roles}")
    if tuple(rec.obs_sizes) != spec.obs_sizes:
        raise CodecError("obs_size", f"begin.obs_sizes {tuple(rec.obs_sizes)}, {spec.name} expects {spec.obs_sizes}")
    if not TEAM_ID.match(rec.team_id):
        raise CodecError("field", f"begin.team_id {rec.team_id!r} is not 64 lowercase hex digits")
    if not 1 <= rec.n_shards <= 65535:
        raise CodecError("field", f"begin.n_shards {rec.n_shards} outside 1..65535")
    if rec.episode_len < 1:
        raise CodecError("field", f"begin.episode_len {rec.episode_len} < 1")
    if rec.execution is not None and rec.execution not in EXECUTIONS:
        raise CodecError("field", f"begin.execution {rec.execution!r} is not one of {', '.join(EXECUTIONS)}")


def check_truth(rec: Truth) -> None:
    check_run(rec.run, "truth")
    if rec.setting not in SETTINGS:
        raise CodecError("field", f"truth.setting {rec.setting!r} is not one of {', '.join(SETTINGS)}")
    _check_unit(rec.rate, "truth.rate")
    if not NO_AGENT <= rec.compromised < MAX_AGENTS:
        raise CodecError("field", f"truth.compromised {rec.compromised} outside -1..{MAX_AGENTS - 1}")
    if rec.overridden and rec.compromised == NO_AGENT:
        raise CodecError("field", "truth.overridden is set but no agent is compromised")


def check_end(rec: End) -> None:
    check_run(rec.run, "end")
    spec = spec_of(rec.env, "end")
    if len(rec.agent_returns) != spec.n_agents:
        raise CodecError("agents", f"end has {len(rec.agent_returns)} agent returns, {spec.name} has {spec.n_agents}")
    values = [rec.team_return, *rec.agent_returns, *rec.metrics.values()]
    _check_finite(np.asarray(values, dtype=np.float64), "end")
    _check_shape(rec.final_agent_pos, (spec.n_agents, 2), "end.final_agent_pos")
    _check_shape(rec.final_landmark_pos, (spec.n_landmarks, 2), "end.final_landmark_pos")
    _check_finite(rec.final_agent_pos, "end.final_agent_pos")
    _check_finite(rec.final_landmark_pos, "end.final_landmark_pos")
    _check_unit(rec.attack_rate, "end.attack_rate")


def check_verdict(rec: Verdict) -> None:
    check_run(rec.run, "verdict")
    _check_finite(np.asarray(list(rec.scores.values()), dtype=np.float64), "verdict.scores")
    if not NO_AGENT <= rec.attributed < MAX_AGENTS:
        raise CodecError("field", f"verdict.attributed {rec.attributed} outside -1..{MAX_AGENTS - 1}")


def check_alarm(rec: Alarm) -> None:
    check_run(rec.run, "alarm")
    _check_finite(np.asarray([rec.value, rec.threshold], dtype=np.float64), "alarm")
    if not NO_AGENT <= rec.attributed < MAX_AGENTS:
        raise CodecError("field", f"alarm.attributed {rec.attributed} outside -1..{MAX_AGENTS - 1}")


def check_scores(rec: Scores) -> None:
    """A run id, 1-255 distinct models, 1-65535 rows, each (episode, t) once, every model a finite score a row."""
    check_run(rec.run, "scores")
    n = rec.n_rows
    if not 1 <= len(rec.scores) <= 255:
        raise CodecError("field", f"scores names {len(rec.scores)} models, a record holds 1..255")
    if not 1 <= n <= 65535 or rec.t.shape != (n,):
        raise CodecError("field", f"scores holds {n} rows and {rec.t.shape[0]} steps; a record holds 1..65535 rows")
    if rec.episode.min() < 0 or rec.t.min() < 0 or rec.t.max() >= 2**32:
        raise CodecError("field", "scores.episode or scores.t outside its unsigned range")
    for name, values in rec.scores.items():
        if values.shape != (n,):
            raise CodecError("field", f"scores[{name}] holds {values.shape[0]} values for {n} rows")
        _check_finite(values, f"scores[{name}]")
    if len(np.unique(rec.episode * 2**32 + rec.t)) != n:
        raise CodecError("field", "scores holds a step (episode, t) twice")


def _check_target(target: int, spec: EnvSpec, what: str) -> None:
    ok = 0 <= target < spec.n_landmarks if spec.has_target else target == NO_AGENT
    if not ok:
        want = f"0..{spec.n_landmarks - 1}" if spec.has_target else "-1"
        raise CodecError("target", f"{what}.target {target}, {spec.name} expects {want}")


def _check_shape(arr: np.ndarray, shape: tuple, what: str) -> None:
    if arr.shape != shape:
        raise CodecError("field", f"{what} has shape {arr.shape}, expected {shape}")


def _check_finite(arr: np.ndarray, what: str) -> None:
    if not np.isfinite(arr).all():
        raise CodecError("nonfinite", f"{what} holds NaN or inf")


def _check_unit(value: float, what: str) -> None:
    if not 0.0 <= value <= 1.0:
        raise CodecError("field", f"{what} {value} outside [0, 1]")
