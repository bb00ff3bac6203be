"""What the wire knows about each environment: agents, roles, observation sizes, landmarks.

Decoders check every step record against the spec of its environment, so a record with the wrong agent
count or observation size is rejected at the edge instead of deep inside a model.
"""

from __future__ import annotations

from dataclasses import dataclass

ACTION_DIM = 5
"""Every agent acts with a 5-vector over the primitives (no-op, -x, +x, -y, +y)."""

ACTION_NAMES = ("noop", "left", "right", "down", "up")

GOOD, ADVERSARY = 0, 1
ROLE_NAMES = {GOOD: "good", ADVERSARY: "adversary"}


@dataclass(frozen=True)
class EnvSpec:
    """The shape of one environment on the wire."""

    name: str
    code: int  # the byte that identifies the environment in a record
    agents: tuple[str, ...]
    roles: tuple[int, ...]
    obs_sizes: tuple[int, ...]
    n_landmarks: int
    has_target: bool

    @property
    def n_agents(self) -> int:
        return len(self.agents)

    @property
    def good_agents(self) -> tuple[int, ...]:
        return tuple(i for i, r in enumerate(self.roles) if r == GOOD)

    @property
    def adversaries(self) -> tuple[int, ...]:
        return tuple(i for i, r in enumerate(self.roles) if r == ADVERSARY)


SPREAD = EnvSpec(
    name="spread",  # mpe2 simple_spread_v3, N=3, local_ratio 0.5
    code=1,
    agents=("agent_0", "agent_1", "agent_2"),
    roles=(GOOD, GOOD, GOOD),
    obs_sizes=(18, 18, 18),  # vel 2, pos 2, landmarks rel 6, others rel 4, comm 4
    n_landmarks=3,
    has_target=False,
)

DECEPTION = EnvSpec(
    name="deception",  # mpe2 simple_adversary_v3, N=2 good agents + 1 adversary, mpe2's agent order
    code=2,
    agents=("adversary_0", "agent_0", "agent_1"),
    roles=(ADVERSARY, GOOD, GOOD),
    obs_sizes=(8, 10, 10),  # adversary: landmarks rel 4, others rel 4; good: target rel 2 + the same
    n_landmarks=2,
    has_target=True,
)

ENVS: dict[str, EnvSpec] = {s.name: s for s in (SPREAD, DECEPTION)}
ENVS_BY_CODE: dict[int, EnvSpec] = {s.code: s for s in ENVS.values()}


def env_spec(name: str) -> EnvSpec:
    """The spec of environment ``name``; a clear error for an unknown one."""
    try:
        return ENVS[name]
    except KeyError:
        raise ValueError(f"unknown environment {name!r}; known: {', '.join(ENVS)}") from None
