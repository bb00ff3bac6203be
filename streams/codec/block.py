"""Step frames in blocks: decoding a message of many step frames at once (the live detector's hot path) and
encoding a batch of steps at once (the generator's).

A generator sends every episode's step t of one run and shard as one message; those frames have one
length and one layout, so they stack into an (n, frame_len) byte matrix whose columns are the fields.
Every check of the frame-by-frame reader runs here too, on whole columns: equal headers, each frame's
CRC32, one environment and run, the layout's shape fields, finite floats, actions in [0, 1], a valid
target. Anything irregular returns None, and the caller decodes frame by frame, which names the error.
The records are the same as frame-by-frame decoding gives (tests hold them equal). Encoding stacks the
steps' arrays and writes the frames column-wise, byte for byte what one-by-one encoding writes; steps that
are not uniform or not valid return None, and the caller encodes one by one, which names the problem.
"""

from __future__ import annotations

import zlib

import numpy as np

from marlguard.streams.codec import validate as v
from marlguard.streams.codec.frame import CRC, HEADER, KIND_STEP, MAGIC, SCHEMA_VERSION
from marlguard.streams.codec.step import LAYOUT_OF, LAYOUTS
from marlguard.streams.codec.wire import MAX_STRING, Writer
from marlguard.streams.envspec import ACTION_DIM, ENVS
from marlguard.streams.errors import CodecError
from marlguard.streams.records import NO_AGENT, Step

HEADER_SIZE, CRC_SIZE = HEADER.size, CRC.size


def decode_step_frames(data: bytes, start: int, n: int, frame_len: int) -> list[Step] | None:
    """The ``n`` step records framed back to back from ``data[start]``, each ``frame_len`` bytes, or None."""
    if n < 2:
        return None
    frames = np.frombuffer(data, np.uint8, count=n * frame_len, offset=start).reshape(n, frame_len)
    if not (frames[:, :HEADER_SIZE] == frames[0, :HEADER_SIZE]).all() or not _crcs_ok(data, start, n, frame_len):
        return None
    body = frames[:, HEADER_SIZE : frame_len - CRC_SIZE]
    lay = LAYOUTS.get(int(body[0, 0]))
    run_len = int(body[0, 1]) | int(body[0, 2]) << 8
    prefix = 3 + run_len
    if lay is None or run_len > MAX_STRING or not (body[:, :prefix] == body[0, :prefix]).all():
        return None
    at32 = prefix + lay.fixed.size
    at64 = at32 + 4 * lay.n_f32
    if body.shape[1] != at64 + 8 * lay.n_f64:
        return None
    try:
        run = bytes(body[0, 3:prefix]).decode("utf-8")
    except UnicodeDecodeError:
        return None
    fixed = body[:, prefix:at32]
    shape = np.frombuffer(lay.fixed.pack(0, 0, *lay.shape_fields, 0), np.uint8)[12:-1]
    if not (fixed[:, 12:-1] == shape).all():
        return None
    f32 = np.ascontiguousarray(body[:, at32:at64]).view("<f4")
    f64 = np.ascontiguousarray(body[:, at64:]).view("<f8")
    target = fixed[:, -1].view(np.int8).astype(np.int64)
    spec = lay.spec
    n_obs = lay.obs_cuts[-1]
    if not (np.isfinite(f32).all() and np.isfinite(f64).all()):
        return None
    acts = f32[:, n_obs:]
    if acts.size and (acts.min() < 0.0 or acts.max() > 1.0):
        return None
    ok_target = (target >= 0) & (target < spec.n_landmarks) if spec.has_target else target == NO_AGENT
    if not ok_target.all():
        return None
    episode = np.ascontiguousarray(fixed[:, 0:8]).view("<u8").ravel().tolist()
    t = np.ascontiguousarray(fixed[:, 8:12]).view("<u4").ravel().tolist()
    return _steps(run, spec, lay, episode, t, target.tolist(), f32, f64)


def _crcs_ok(data: bytes, start: int, n: int, frame_len: int) -> bool:
    view, crc = memoryview(data), zlib.crc32
    for k in range(start, start + n * frame_len, frame_len):
        end = k + frame_len - CRC_SIZE
        if crc(view[k:end]) != int.from_bytes(view[end : end + CRC_SIZE], "little"):
            return False
    return True


def _steps(run, spec, lay, episode, t, target, f32, f64) -> list[Step]:
    f32.flags.writeable = False
    f64.flags.writeable = False
    n_agents, c, n_lm = spec.n_agents, lay.obs_cuts, spec.n_landmarks
    obs = [f32[:, c[i] : c[i + 1]] for i in range(n_agents)]
    acts = f32[:, c[-1] :].reshape(-1, n_agents, ACTION_DIM)
    rewards = f64[:, :n_agents]
    agents = f64[:, n_agents : 3 * n_agents].reshape(-1, n_agents, 2)
    landmarks = f64[:, 3 * n_agents :].reshape(-1, n_lm, 2)
    name, new = spec.name, object.__new__
    out = []
    for k, per_agent in enumerate(zip(*obs, strict=True)):
        rec = new(Step)  # as Step.trusted, plus the wire's float block (observations then actions)
        rec.__dict__.update(run=run, episode=episode[k], t=t[k], env=name, obs=per_agent, actions=acts[k],
                            rewards=rewards[k], agent_pos=agents[k], landmark_pos=landmarks[k], target=target[k],
                            _f32=f32[k])
        out.append(rec)
    return out


def encode_step_frames(steps: list[Step]) -> np.ndarray | None:
    """(n, frame_len) uint8, row k the frame of ``steps[k]``; None unless all share one run and environment
    and are valid (the one-by-one encoder then raises the precise error)."""
    if len(steps) < 2 or len({(s.run, s.env) for s in steps}) != 1 or steps[0].env not in ENVS:
        return None
    try:
        v.check_run(steps[0].run, "step")
    except CodecError:
        return None
    lay = LAYOUT_OF[steps[0].env]
    blocks = _stack(steps, lay.spec)
    if blocks is None:
        return None
    f32, f64, target = blocks
    return _frames(steps, lay, f32, f64, target)


def _stack(steps: list[Step], spec):
    n, n_agents = len(steps), spec.n_agents
    try:
        # np.array of a list of equal arrays, not np.stack: a third of the cost for many small arrays
        obs = [np.array([s.obs[i] for s in steps], "<f4") for i in range(n_agents)]
        acts = np.array([s.actions for s in steps], "<f4")
        f64 = np.concatenate([np.array([s.rewards for s in steps], "<f8"),
                              np.array([s.agent_pos for s in steps], "<f8").reshape(n, -1),
                              np.array([s.landmark_pos for s in steps], "<f8").reshape(n, -1)], axis=1)
    except (ValueError, IndexError, TypeError):
        return None
    if tuple(o.shape[1] for o in obs) != spec.obs_sizes or any(len(s.obs) != n_agents for s in steps):
        return None
    if acts.shape[1:] != (n_agents, ACTION_DIM) or f64.shape[1] != 3 * n_agents + 2 * spec.n_landmarks:
        return None
    f32 = np.concatenate([*obs, acts.reshape(n, -1)], axis=1)
    target = np.array([s.target for s in steps], np.int64)
    ok_target = (target >= 0) & (target < spec.n_landmarks) if spec.has_target else target == NO_AGENT
    if not (np.isfinite(f32).all() and np.isfinite(f64).all() and ok_target.all()):
        return None
    if acts.size and (acts.min() < 0.0 or acts.max() > 1.0):
        return None
    return f32, f64, target


def _frames(steps, lay, f32, f64, target) -> np.ndarray:
    n = len(steps)
    w = Writer()
    w.u8(lay.spec.code)
    w.string(steps[0].run)
    prefix = w.body()
    fixed_at = HEADER_SIZE + len(prefix)
    body_len = len(prefix) + lay.fixed.size + f32.shape[1] * 4 + f64.shape[1] * 8
    template = HEADER.pack(MAGIC, SCHEMA_VERSION, KIND_STEP, body_len) + prefix + lay.fixed.pack(0, 0, *lay.shape_fields, 0)
    frame_len = body_len + HEADER_SIZE + CRC_SIZE
    out = np.zeros((n, frame_len), np.uint8)
    out[:, : len(template)] = np.frombuffer(template, np.uint8)
    episode = np.array([s.episode for s in steps], "<u8")
    t = np.array([s.t for s in steps], "<u4")
    out[:, fixed_at : fixed_at + 8] = episode.view(np.uint8).reshape(n, 8)
    out[:, fixed_at + 8 : fixed_at + 12] = t.view(np.uint8).reshape(n, 4)
    out[:, fixed_at + lay.fixed.size - 1] = target.astype(np.int8).view(np.uint8)
    at32 = fixed_at + lay.fixed.size
    at64 = at32 + f32.shape[1] * 4
    out[:, at32:at64] = np.ascontiguousarray(f32).view(np.uint8)
    out[:, at64 : frame_len - CRC_SIZE] = np.ascontiguousarray(f64).view(np.uint8)
    body_end = frame_len - CRC_SIZE
    crc = np.fromiter((zlib.crc32(row[:body_end]) for row in out), np.uint32, n)
    out[:, body_end:] = crc.astype("<u4").view(np.uint8).reshape(n, CRC_SIZE)
    return out
