"""Hypothesis strategies for valid records of both environments."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from marlguard.streams.envspec import ACTION_DIM, ENVS
from marlguard.streams.records import Begin, Diagnostic, End, Step, Truth, Verdict

runs = st.from_regex(r"[A-Za-z0-9_.-]{1,64}", fullmatch=True)
episodes = st.integers(0, 2**64 - 1)
steps_t = st.integers(0, 2**32 - 1)
finite64 = st.floats(allow_nan=False, allow_infinity=False, width=64)
texts = st.text(max_size=40)
envs = st.sampled_from(sorted(ENVS))


def f32(shape):
    return hnp.arrays(np.float32, shape, elements=st.floats(-1e6, 1e6, width=32))


def f64(shape):
    return hnp.arrays(np.float64, shape, elements=st.floats(-1e6, 1e6))


@st.composite
def step_records(draw, env=None):
    spec = ENVS[env or draw(envs)]
    n = spec.n_agents
    obs = tuple(draw(f32((k,))) for k in spec.obs_sizes)
    actions = draw(hnp.arrays(np.float32, (n, ACTION_DIM), elements=st.floats(0, 1, width=32)))
    target = draw(st.integers(0, spec.n_landmarks - 1)) if spec.has_target else -1
    return Step(draw(runs), draw(episodes), draw(steps_t), spec.name, obs, actions, draw(f64((n,))),
                draw(f64((n, 2))), draw(f64((spec.n_landmarks, 2))), target)


@st.composite
def begin_records(draw):
    spec = ENVS[draw(envs)]
    team = draw(st.binary(min_size=32, max_size=32)).hex()
    return Begin(draw(runs), draw(episodes), spec.name, spec.agents, spec.roles, spec.obs_sizes, team,
                 draw(st.integers(0, 2**64 - 1)), draw(st.integers(1, 65535)), draw(st.integers(1, 2**32 - 1)),
                 draw(st.sampled_from(["soft", "sampled"])))


@st.composite
def truth_records(draw):
    compromised = draw(st.integers(-1, 15))
    overridden = draw(st.booleans()) and compromised >= 0
    return Truth(draw(runs), draw(episodes), draw(steps_t), overridden, compromised, draw(texts),
                 draw(st.sampled_from(["none", "white", "black"])), draw(st.floats(0, 1)))


@st.composite
def end_records(draw):
    spec = ENVS[draw(envs)]
    metrics = draw(st.dictionaries(st.text(max_size=20), finite64, max_size=4))
    return End(draw(runs), draw(episodes), spec.name, draw(st.integers(0, 2**32 - 1)), draw(finite64),
               tuple(draw(finite64) for _ in range(spec.n_agents)), metrics, draw(st.floats(0, 1)),
               draw(f64((spec.n_agents, 2))), draw(f64((spec.n_landmarks, 2))))


@st.composite
def verdict_records(draw):
    scores = draw(st.dictionaries(st.text(max_size=20), finite64, max_size=8))
    return Verdict(draw(runs), draw(episodes), draw(steps_t), scores, draw(st.booleans()), draw(texts),
                   draw(st.integers(0, 2**32 - 1)), draw(st.integers(-1, 15)))


@st.composite
def diag_records(draw):
    return Diagnostic(*(draw(texts) for _ in range(6)), count=draw(st.integers(0, 2**64 - 1)),
                      time_ns=draw(st.integers(0, 2**64 - 1)))


any_record = st.one_of(step_records(), begin_records(), truth_records(), end_records(), verdict_records(),
                       diag_records())
