"""The attack protocol: how an attacker overrides the compromised agent's action, step by step.

An attack sees what its setting allows (white-box: the true policy's pi(a|o); black-box: only
observations, actions and its own replica models), decides per world whether to override the compromised
agent m at step t, and proposes the override. The rollout executes

    a_t^m <- override_t   where the attack fires,   a_t^m (the policy's own action) elsewhere,

and records truth = "fired" for exactly those steps. Only agent m's executed action ever changes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from marlguard.streams.envspec import GOOD, EnvSpec


def default_compromised(spec: EnvSpec) -> int:
    """The paper's choice: agent 0 in spread, the first good agent in deception."""
    return next(i for i, role in enumerate(spec.roles) if role == GOOD)


@dataclass
class StepView:
    """What an attack may look at when deciding step t for B worlds.

    ``obs`` per-agent (B, obs_i) float32; ``probs`` the true policy's pi(a|o) (B, N, 5) — a black-box
    attack must not read it; ``executed`` the actions the team is about to execute (B, N, 5) float32;
    ``world`` the batch of worlds (white-box only: counterfactual attacks simulate on its copies);
    ``team`` the team being run (white-box only: its teammates' policies).
    """

    t: int
    obs: list[np.ndarray]
    probs: np.ndarray
    executed: np.ndarray
    world: object | None = None
    team: object | None = None


class Attack:
    """Base class of every attack; subclasses set the class attributes and implement ``decide``.

    ``rate`` is the requested attack rate in [0, 1]; ``compromised`` the attacked agent (None = the
    paper's default for the environment); ``setting`` "white" or "black".
    """

    name: ClassVar[str] = "none"
    settings: ClassVar[tuple[str, ...]] = ("white",)
    envs: ClassVar[tuple[str, ...]] = ("spread", "deception")
    random: ClassVar[bool] = True  # draws from per-episode random streams

    def __init__(self, rate: float = 0.0, setting: str = "white", compromised: int | None = None):
        if not 0.0 <= rate <= 1.0:
            raise ValueError(f"attack rate {rate} outside [0, 1]")
        if setting not in self.settings:
            raise ValueError(f"attack {self.name!r} has no {setting!r} setting (it has {', '.join(self.settings)})")
        self.rate, self.setting, self.compromised = rate, setting, compromised

    def begin(self, spec: EnvSpec, seeds: np.ndarray, episode_len: int = 25) -> None:
        """Starts a batch of episodes of ``episode_len`` steps; per-episode random streams come from the
        episode seeds."""
        if spec.name not in self.envs:
            raise ValueError(f"attack {self.name!r} does not apply to {spec.name} (only {', '.join(self.envs)})")
        self.spec_, self.episode_len_ = spec, episode_len
        self.m_ = default_compromised(spec) if self.compromised is None else self.compromised
        if not 0 <= self.m_ < spec.n_agents:
            raise ValueError(f"compromised agent {self.m_} is not one of 0..{spec.n_agents - 1}")
        # One generator per episode, keyed by (seed, attack name): results never depend on batching.
        salt = int.from_bytes(self.name.encode()[:8].ljust(8, b"\0"), "little")
        self.rngs_ = [np.random.default_rng([int(s), salt]) for s in seeds] if self.random else []

    def pi(self, view: StepView) -> np.ndarray:
        """pi_m(a|o_t^m) as this setting may know it, (B, 5): the true policy in white-box; the black-box
        setting answers with the attacker's behavioural-cloning replica (set by ``use_replica``)."""
        if self.setting == "white":
            return view.probs[:, self.m_]
        replica = getattr(self, "replica_", None)
        if replica is None:
            raise ValueError(f"black-box {self.name!r} attack needs a replica model (use_replica) before it runs")
        return replica.probs(view.t, view.obs[self.m_])

    def use_replica(self, replica) -> Attack:
        """Gives a black-box attack its replica of agent m's policy; returns self."""
        self.replica_ = replica
        return self

    def decide(self, view: StepView) -> tuple[np.ndarray, np.ndarray]:
        """(fire (B,) bool, override actions (B, 5) float32 for agent m, used where fire is True)."""
        b = view.executed.shape[0]
        return np.zeros(b, dtype=bool), view.executed[:, self.m_].copy()

    @property
    def label(self) -> tuple[str, str]:
        """(attack, setting) as truth records carry them; a clean run is ("none", "none")."""
        return (self.name, self.setting) if self.name != "none" else ("none", "none")


class NoAttack(Attack):
    """The clean team: never overrides."""

    name = "none"
    random = False
