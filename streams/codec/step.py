"""The step body, the codec's hot path: one precomputed layout per environment.

A step body is ``env u8 | run str | fixed part | f32 block | f64 block`` where the fixed part is
``episode u64, t u32, n_agents u8, obs_size u16 x N, n_landmarks u8, target i8`` and the blocks hold
observations then actions (float32) and rewards, agent positions, landmark positions (float64). Reading
and checking each block in one numpy call keeps a step at a few microseconds.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from marlguard.streams.codec import validate as v
from marlguard.streams.codec.wire import Reader, Writer
from marlguard.streams.envspec import ACTION_DIM, ENVS, ENVS_BY_CODE, EnvSpec
from marlguard.streams.errors import CodecError
from marlguard.streams.records import Step


@dataclass(frozen=True)
class StepLayout:
    spec: EnvSpec
    fixed: struct.Struct
    shape_fields: tuple  # (n_agents, *obs_sizes, n_landmarks) as they must appear on the wire
    obs_cuts: tuple[int, ...]  # offsets of each agent's observation in the f32 block
    n_f32: int
    n_f64: int

    @classmethod
    def of(cls, spec: EnvSpec) -> StepLayout:
        n, n_lm = spec.n_agents, spec.n_landmarks
        cuts = tuple(int(c) for c in np.cumsum((0, *spec.obs_sizes)))
        return cls(spec, struct.Struct(f"<QIB{n}HBb"), (n, *spec.obs_sizes, n_lm), cuts,
                   cuts[-1] + n * ACTION_DIM, 3 * n + 2 * n_lm)


LAYOUTS = {code: StepLayout.of(spec) for code, spec in ENVS_BY_CODE.items()}
LAYOUT_OF = {lay.spec.name: lay for lay in LAYOUTS.values()}


def write_step(w: Writer, r: Step) -> None:
    """Appends the body of ``r`` after checking it as a decoder would."""
    spec = v.check_step_shapes(r)
    lay = LAYOUT_OF[spec.name]
    f32 = np.concatenate([*r.obs, r.actions.reshape(-1)])
    f64 = np.concatenate([r.rewards, r.agent_pos.reshape(-1), r.landmark_pos.reshape(-1)])
    if not (np.isfinite(f32).all() and np.isfinite(f64).all()):
        v.check_step(r)  # the slow path names the field holding NaN or inf
    v.check_step_values(r, spec)
    w.u8(spec.code)
    w.string(r.run)
    w.parts.append(lay.fixed.pack(r.episode, r.t, *lay.shape_fields, r.target))
    w.parts.append(f32.astype("<f4", copy=False).tobytes())
    w.parts.append(f64.astype("<f8", copy=False).tobytes())


def read_step(rd: Reader) -> Step:
    spec = v.spec_by_code(rd.u8("env"), "step")
    lay = LAYOUTS[spec.code]
    run = rd.string("run")
    at = rd._take(lay.fixed.size, "fixed fields")
    episode, t, *shape, target = lay.fixed.unpack_from(rd.data, at)
    if tuple(shape) != lay.shape_fields:
        _explain_shape(tuple(shape), lay)
    f32 = rd.array("<f4", lay.n_f32, "obs+actions")
    f64 = rd.array("<f8", lay.n_f64, "rewards+positions")
    n, c = spec.n_agents, lay.obs_cuts
    obs = tuple(f32[c[i] : c[i + 1]] for i in range(n))
    rec = Step.trusted(run, episode, t, spec.name, obs, f32[c[-1] :].reshape(n, ACTION_DIM), f64[:n],
                       f64[n : 3 * n].reshape(n, 2), f64[3 * n :].reshape(spec.n_landmarks, 2), target)
    v.check_step_values(rec, spec)
    return rec


def _explain_shape(shape: tuple, lay: StepLayout) -> None:
    """Raises the error naming the first field that does not fit the environment."""
    spec = lay.spec
    n = shape[0]
    if n != spec.n_agents:
        raise CodecError("agents", f"step has {n} agents, {spec.name} has {spec.n_agents}")
    sizes = tuple(shape[1:-1])
    if sizes != spec.obs_sizes:
        raise CodecError("obs_size", f"step observation sizes {sizes}, {spec.name} expects {spec.obs_sizes}")
    raise CodecError("landmarks", f"step has {shape[-1]} landmarks, {spec.name} has {spec.n_landmarks}")


__all__ = ["ENVS", "LAYOUTS", "LAYOUT_OF", "read_step", "write_step"]
