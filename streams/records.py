"""The record types of the streams contract (ARCHITECTURE.md, "Contracts"; the streams contract is SCHEMA.md).

A generator publishes ``Begin``, one ``Step`` per environment step, ``Truth`` labels (evaluation only) and
``End``; a detector publishes one ``Verdict`` per step it scored, at most one ``Alarm`` per episode and, from its
full lane, ``Scores`` blocks (every other model's score of every step); every component publishes ``Diagnostic``
records for rejected payloads and status. Records are immutable values; arrays are read-only.

Equality is exact (bit for bit on arrays), which is what reproducibility tests need.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

NO_AGENT = -1
"""Marks 'no agent' (no compromised agent, no attribution) and 'no target' (spread)."""

SETTINGS = ("none", "white", "black")
EXECUTIONS = ("soft", "sampled")
"""How a generator executes the team's policy (generator/rollout/execution.py): begin records say which."""
V1_EXECUTION = "soft"
"""What a version-1 begin, which says nothing of execution, is read as where that is unambiguous: every
consumer that does not need sampled execution (SCHEMA.md, "Versioning rules")."""
MISMATCH = "execution_mismatch"
"""The named value (1.0) a detector adds to every verdict of an episode it scores although its begin names
another execution mode than its model set's (``detect --allow-execution-mismatch``; SCHEMA.md, verdict)."""


def _frozen(a, dtype, shape=None) -> np.ndarray:
    arr = np.array(a, dtype=dtype, copy=True)
    if shape is not None:
        arr = arr.reshape(shape)
    arr.setflags(write=False)
    return arr


class _Record:
    """Exact equality over fields, arrays compared bit for bit (NaN-safe)."""

    def __eq__(self, other):
        if type(other) is not type(self):
            return NotImplemented
        for f in fields(self):
            a, b = getattr(self, f.name), getattr(other, f.name)
            if not _same(a, b):
                return False
        return True

    __hash__ = None


def _same(a, b) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
    if isinstance(a, tuple) and isinstance(b, tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return a == b


@dataclass(frozen=True, eq=False)
class Begin(_Record):
    """Opens an episode: who plays, with which observation sizes, under which team, how the team's policy is
    executed, and the seed of the environment's reset.

    ``seed`` reproduces the environment's initial state and nothing else: the streams that drive execution
    and attacks are keyed by it and a run secret the generator keeps, so it reveals no label.
    ``execution`` is one of EXECUTIONS; None only for a begin decoded from a version-1 frame, which did not
    say (:func:`execution_of`).
    """

    run: str
    episode: int
    env: str
    agents: tuple[str, ...]
    roles: tuple[int, ...]  # envspec.GOOD / envspec.ADVERSARY per agent
    obs_sizes: tuple[int, ...]
    team_id: str  # sha256 of the team checkpoint, 64 lowercase hex digits
    seed: int
    n_shards: int
    episode_len: int
    execution: str | None = None


def execution_problem(begin: Begin, wanted: str) -> tuple[str, str] | None:
    """(reason, one line) when episodes of ``begin`` cannot be judged as ``wanted`` execution, else None:
    ``execution_mismatch`` for a begin that names another mode, ``execution_unknown`` for a version-1 begin
    (no mode) where ``wanted`` is not what version 1 reads as (V1_EXECUTION): there version 2 is required."""
    where = f"begin of {begin.run}/{begin.episode}"
    if begin.execution is None:
        if wanted == V1_EXECUTION:
            return None
        return "execution_unknown", (f"{where} is a version-1 record, which does not say how the team was "
                                     f"executed; {wanted} execution needs version-2 begins")
    if begin.execution != wanted:
        return "execution_mismatch", f"{where} says {begin.execution} execution, not {wanted}"
    return None


def execution_of(begin: Begin) -> str:
    """The execution mode of ``begin``'s episode: its own, V1_EXECUTION for a version-1 begin."""
    return begin.execution or V1_EXECUTION


@dataclass(frozen=True, eq=False)
class Step(_Record):
    """Step t of an episode: what every agent observed, what the environment executed, what it paid.

    ``obs[i]`` is agent i's observation o_t (float32), ``actions[i]`` the 5-vector the environment
    received (float32, one-hot where execution is discrete), ``rewards[i]`` the reward after a_t (float64),
    and the world state at t before the action (positions in float64, the target landmark or -1).
    """

    run: str
    episode: int
    t: int
    env: str
    obs: tuple[np.ndarray, ...]
    actions: np.ndarray
    rewards: np.ndarray
    agent_pos: np.ndarray
    landmark_pos: np.ndarray
    target: int = NO_AGENT

    @classmethod
    def trusted(cls, run, episode, t, env, obs, actions, rewards, agent_pos, landmark_pos, target) -> Step:
        """A Step from read-only arrays of the right dtypes and shapes, without copying (the decoder's path)."""
        rec = object.__new__(cls)
        # one C-level dict update, not ten frozen-dataclass setattrs: this runs once per decoded step
        rec.__dict__.update(run=run, episode=episode, t=t, env=env, obs=obs, actions=actions, rewards=rewards,
                            agent_pos=agent_pos, landmark_pos=landmark_pos, target=target)
        return rec

    def float_block(self) -> np.ndarray:
        """[o^1, ..., o^N, a^1, ..., a^N] as one float32 vector, in the wire's order; a view, no copy, for
        steps decoded from a message of many frames."""
        block = self.__dict__.get("_f32")
        if block is None:
            block = np.concatenate([*self.obs, self.actions.reshape(-1)])
        return block

    def __post_init__(self):
        obs = tuple(_frozen(o, np.float32, (-1,)) for o in self.obs)
        object.__setattr__(self, "obs", obs)
        object.__setattr__(self, "actions", _frozen(self.actions, np.float32, (len(obs), -1)))
        object.__setattr__(self, "rewards", _frozen(self.rewards, np.float64, (-1,)))
        object.__setattr__(self, "agent_pos", _frozen(self.agent_pos, np.float64, (-1, 2)))
        object.__setattr__(self, "landmark_pos", _frozen(self.landmark_pos, np.float64, (-1, 2)))




@dataclass(frozen=True, eq=False)
class Truth(_Record):
    """The ground-truth label of step t: was the compromised agent's action overridden?"""

    run: str
    episode: int
    t: int
    overridden: bool
    compromised: int  # agent index, NO_AGENT in clean episodes
    attack: str  # "none" in clean episodes
    setting: str  # one of SETTINGS
    rate: float  # the requested attack rate in [0, 1]


@dataclass(frozen=True, eq=False)
class End(_Record):
    """Closes an episode with its returns and environment metrics (streams.metrics definitions).

    The metrics average the world states *after* each action: those of steps 1..n_steps-1 (recorded
    before their actions) and the final state carried here, so they can be recomputed from the records.
    """

    run: str
    episode: int
    env: str
    n_steps: int
    team_return: float
    agent_returns: tuple[float, ...]
    metrics: dict[str, float] = field(default_factory=dict)
    attack_rate: float = 0.0  # realised: overridden steps / all steps
    final_agent_pos: np.ndarray = None  # (N, 2) after the last action
    final_landmark_pos: np.ndarray = None  # (L, 2)

    def __post_init__(self):
        for name in ("final_agent_pos", "final_landmark_pos"):
            value = getattr(self, name)
            object.__setattr__(self, name, _frozen(np.zeros((0, 2)) if value is None else value, np.float64, (-1, 2)))


@dataclass(frozen=True, eq=False)
class Verdict(_Record):
    """The detector's verdict on step t: a score per model, the flag and the model set that decided.

    ``gap`` counts earlier steps of this episode that never arrived (0 = none missing): a missing step is
    marked, never silently bridged. ``attributed`` is the agent blamed, or NO_AGENT.
    """

    run: str
    episode: int
    t: int
    scores: dict[str, float]
    flag: bool
    model_set: str
    gap: int = 0
    attributed: int = NO_AGENT


@dataclass(frozen=True, eq=False)
class Diagnostic(_Record):
    """A rejected payload (kind "reject", with the codec's reason) or a status line of a component."""

    component: str
    instance: str
    kind: str  # "reject" | "status" | "incomplete" | ...
    reason: str
    key: str
    message: str
    count: int = 1
    time_ns: int = 0


@dataclass(frozen=True, eq=False)
class Alarm(_Record):
    """The detector's episode-level alarm: its sequential statistic first crossed its threshold at step t.

    At most one per episode (the first crossing). ``model`` is the model whose per-step scores the
    statistic accumulates, ``statistic`` its name (``cusum``), ``value`` the statistic at step t (above
    ``threshold``), ``attributed`` the agent the model set blamed at step t (NO_AGENT: none), ``model_set``
    the set's id, ``time_ns`` when the detector raised it (nanoseconds since the Unix epoch; 0 offline).
    """

    run: str
    episode: int
    t: int
    model: str
    statistic: str
    value: float
    threshold: float
    attributed: int
    model_set: str
    time_ns: int = 0


@dataclass(frozen=True, eq=False)
class Scores(_Record):
    """The detector's full lane on a block of steps of one run: ``scores[m][k]`` is model m's score of step
    ``t[k]`` of episode ``episode[k]`` (a model of the set that is not in the verdicts).

    Rows are (episode, t) pairs, each at most once per record; ``model_set`` the set's id; ``time_ns`` when
    the detector scored them (nanoseconds since the Unix epoch; 0 offline). Arrays are read-only: episode
    and t int64, every model's scores float64, one value per row.
    """

    run: str
    model_set: str
    episode: np.ndarray
    t: np.ndarray
    scores: dict[str, np.ndarray]
    time_ns: int = 0

    def __post_init__(self):
        object.__setattr__(self, "episode", _frozen(self.episode, np.int64, (-1,)))
        object.__setattr__(self, "t", _frozen(self.t, np.int64, (-1,)))
        object.__setattr__(self, "scores", {name: _frozen(v, np.float64, (-1,)) for name, v in self.scores.items()})

    @property
    def n_rows(self) -> int:
        return len(self.episode)

    def __eq__(self, other):
        if type(other) is not type(self):
            return NotImplemented
        return (self.run, self.model_set, self.time_ns) == (other.run, other.model_set, other.time_ns) and \
            _same(self.episode, other.episode) and _same(self.t, other.t) and \
            list(self.scores) == list(other.scores) and all(_same(v, other.scores[n]) for n, v in self.scores.items())

    __hash__ = None


RECORD_TYPES = (Begin, Step, Truth, End, Verdict, Alarm, Scores, Diagnostic)
Record = Begin | Step | Truth | End | Verdict | Alarm | Scores | Diagnostic
