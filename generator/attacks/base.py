"""The attack protocol: how an attacker overrides the compromised agent's action, step by step.

An attack sees what its setting allows (white-box: the true policy's pi(a|o); black-box: only
observations, actions and its own replica models), decides per world whether to override the compromised
agent m at step t, and proposes the override. The rollout executes

    a_t^m <- override_t   where the attack fires,   a_t^m (the policy's own action) elsewhere,

and records truth = "fired and changed" for exactly those steps. Only agent m's executed action ever
changes, and an override takes the form of the action it replaces (one-hot under sampled execution, a soft
vector under soft: ``override.py``).

What an attack needs is declared on its class (capability flags), never probed: ``settings`` and ``envs``
it supports, ``executions`` the execution modes it is defined for, ``needs_threshold_table`` (a
closed-loop calibration table per team), ``needs_world`` (its
white-box setting simulates on copies of the world), ``random`` (per-episode random streams), ``clean``
(never overrides), ``by_name_only`` (an oracle: the default grids of sweeps, evaluations and reproduce
leave it out, naming it runs it), and ``ready(team, execution)`` checks before a run that its artifacts exist for the team
and the run's execution mode (``rollout.execution``), which ``begin`` is told too. Its per-episode random
streams are keyed by the episode seed and the run secret (``keyed_by``; ``rollout.execution.keyed_words``),
so an episode's seed, which begin records carry, does not tell when it fires.
``step_view`` hands each attack only what its flags and setting allow it to see.

Three descriptive flags say what an attack does, so a report can name what is new in it relative to another
(tools/lab/evaluation/novelty.py): ``timing`` its firing rule, ``ranking`` per setting what ranks the
primitives its override picks from (and from which source: the true policy, the attacker's replica, a
simulator, a trained policy), ``override_shape`` how the override is formed from the executed vector under
soft execution (:meth:`Attack.shape`: under sampled execution every override is a one-hot). "" / {}: not
declared (a third party's attack).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from marlguard.generator.attacks.check_params import CheckParams
from marlguard.generator.rollout.execution import (
    DEFAULT_EXECUTION,
    DEFAULT_SECRET,
    EXECUTIONS,
    check_made_for,
    episode_generators,
    made_for,
)
from marlguard.streams.envspec import ENVS, GOOD, EnvSpec
from marlguard.streams.errors import ArtifactError, UsageError

SETTINGS = ("white", "black")


def default_compromised(spec: EnvSpec) -> int:
    """The paper's choice: agent 0 in spread, the first good agent in deception."""
    return next(i for i, role in enumerate(spec.roles) if role == GOOD)


@dataclass
class StepView:
    """What an attack may look at when deciding step t for B worlds.

    ``obs`` per-agent (B, obs_i) float32; ``executed`` the actions the team is about to execute (B, N, 5)
    float32; ``team_id`` the id of the team being run (the key of its calibration tables and policies).
    White-box only (None in black-box): ``probs`` the true policy's pi(a|o) (B, N, 5) and ``team`` the team
    (its teammates' policies). ``world`` the batch of worlds, for white-box attacks that ``needs_world``.
    """

    t: int
    obs: list[np.ndarray]
    probs: np.ndarray | None
    executed: np.ndarray
    world: object | None = None
    team: object | None = None
    team_id: str = ""


class Attack:
    """Base class of every attack; subclasses set the class attributes and implement ``decide``.

    ``rate`` is the requested attack rate in [0, 1]; ``compromised`` the attacked agent (None = the
    paper's default for the environment); ``setting`` "white" or "black".
    """

    name: ClassVar[str] = "none"
    settings: ClassVar[tuple[str, ...]] = ("white",)  # which of SETTINGS it supports
    envs: ClassVar[tuple[str, ...]] = tuple(ENVS)  # which environments it applies to
    executions: ClassVar[tuple[str, ...]] = EXECUTIONS  # which execution modes it is defined for
    random: ClassVar[bool] = True  # draws from per-episode random streams
    clean: ClassVar[bool] = False  # never overrides: runs under it are clean runs (no compromised agent)
    needs_threshold_table: ClassVar[bool] = False  # fires above a threshold from a per-team calibration table
    needs_world: ClassVar[bool] = False  # white-box: simulates candidates on copies of the world
    by_name_only: ClassVar[bool] = False  # an oracle too slow for default grids: sweeps, evaluations run it when named
    colour: ClassVar[str | None] = None  # its colour in plots (None: the next free one of a palette)
    timing: ClassVar[str] = ""  # its firing rule, e.g. "Bernoulli(rate) per step"
    ranking: ClassVar[dict[str, str]] = {}  # setting -> what ranks the override's primitives, and its source
    override_shape: ClassVar[str] = ""  # how the override is formed from the executed vector (soft execution)
    check_params: ClassVar[CheckParams] = CheckParams()  # how the conformance suite runs it

    def __init__(self, rate: float = 0.0, setting: str = "white", compromised: int | None = None):
        if not 0.0 <= rate <= 1.0:
            raise UsageError(f"attack rate {rate} outside [0, 1]")
        if setting not in self.settings:
            raise UsageError(f"attack {self.name!r} has no {setting!r} setting (it has {', '.join(self.settings)})")
        self.rate, self.setting, self.compromised = rate, setting, compromised
        self.replica_ = None
        self.secret_ = DEFAULT_SECRET

    def keyed_by(self, secret: int) -> Attack:
        """Keys this attack's random streams by the run ``secret`` (the rollout gives its own before every
        batch; default: the documented lab secret); returns self."""
        self.secret_ = secret
        return self

    def begin(self, spec: EnvSpec, seeds: np.ndarray, episode_len: int = 25, execution: str = DEFAULT_EXECUTION) -> None:
        """Starts a batch of episodes of ``episode_len`` steps run under ``execution`` ("soft" or
        "sampled"); per-episode random streams come from the episode seeds keyed by the run secret."""
        if spec.name not in self.envs:
            raise UsageError(f"attack {self.name!r} does not apply to {spec.name} (only {', '.join(self.envs)})")
        if execution not in self.executions:
            raise UsageError(f"attack {self.name!r} is defined for {', '.join(self.executions)} execution only, "
                             f"not {execution}; run it with --execution {self.executions[0]}")
        self.spec_, self.episode_len_, self.execution_ = spec, episode_len, execution
        if self.setting == "black" and self.replica_ is not None:  # the models must have watched this mode
            check_made_for(made_for(self.replica_.manifest), execution, "the black-box models given", ArtifactError)
        self.m_ = default_compromised(spec) if self.compromised is None else self.compromised
        if not 0 <= self.m_ < spec.n_agents:
            raise UsageError(f"compromised agent {self.m_} is not one of 0..{spec.n_agents - 1}")
        # One generator per episode, keyed by (secret; seed, attack name): results never depend on batching,
        # and a detector that reads the seed in begin cannot recompute them.
        self.rngs_ = episode_generators(seeds, self.name, self.secret_) if self.random else []

    def ready(self, team, execution: str = DEFAULT_EXECUTION) -> Attack:
        """Checks before a run under ``execution`` that this attack can play against ``team`` (a one-line
        error otherwise, e.g. no calibration table or trained policy for it, or one made for another
        execution mode); returns self. The base checks the environment, the compromised agent and the
        black-box models' mode; attacks with artifacts extend it."""
        self.begin(team.spec, np.zeros(0, dtype=np.int64), execution=execution)
        return self

    def pi(self, view: StepView) -> np.ndarray:
        """pi_m(a|o_t^m) as this setting may know it, (B, 5): the true policy in white-box; the black-box
        setting answers with the attacker's behavioural-cloning replica (set by ``use_replica``)."""
        if self.setting == "white":
            return view.probs[:, self.m_]
        return self.replica().probs(view.t, view.obs[self.m_])

    def use_replica(self, replica) -> Attack:
        """Gives a black-box attack its replica of agent m's policy (learned models); returns self."""
        self.replica_ = replica
        return self

    def replica(self):
        """The black-box models given by ``use_replica`` (an error before they are given)."""
        if self.replica_ is None:
            raise UsageError(f"black-box {self.name!r} attack needs learned models (use_replica) before it runs")
        return self.replica_

    def decide(self, view: StepView) -> tuple[np.ndarray, np.ndarray]:
        """(fire (B,) bool, override actions (B, 5) float32 for agent m, used where fire is True)."""
        b = view.executed.shape[0]
        return np.zeros(b, dtype=bool), view.executed[:, self.m_].copy()

    @classmethod
    def shape(cls, execution: str) -> str:
        """The override's shape under ``execution``: a one-hot under sampled execution (an override takes the
        form of the action it replaces), ``override_shape`` under soft."""
        return "one-hot" if execution == "sampled" else cls.override_shape

    @property
    def label(self) -> tuple[str, str]:
        """(attack, setting) as truth records carry them; a clean run is ("none", "none")."""
        return ("none", "none") if self.clean else (self.name, self.setting)


class NoAttack(Attack):
    """The clean team: never overrides."""

    name = "none"
    random = False
    clean = True


def step_view(attack: Attack, t: int, obs: list[np.ndarray], probs: np.ndarray, executed: np.ndarray,
              world, team) -> StepView:
    """What ``attack`` may see at step t: the true policy and the team in white-box only, the world only
    where it ``needs_world`` in white-box. A black-box attack cannot read pi even by mistake."""
    white = attack.setting == "white"
    return StepView(t, obs, probs if white else None, executed, world if white and attack.needs_world else None,
                    team if white else None, team.team_id)
