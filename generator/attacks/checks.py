"""The attack conformance suite, as library code a third party can run on its own attack.

    from marlguard.generator.attacks.checks import check_attack, checks_for

    check_attack(MyAttack)                       # every setting x env x execution mode it declares;
                                                 # AssertionError on a failure
    for name, check in checks_for(MyAttack, "white", "spread", execution="sampled"):
        check()                                  # one named check (unittest.SkipTest where it cannot run here)

Each (class, setting, env, execution mode) is one ``Trial`` on that environment's shipped team (or a given
one), whose runs its checks share, each made once when a check first needs it. The checks (ARCHITECTURE.md,
"Contracts" and "Definitions"):

- flags                 the capability flags are consistent with what the attack does and refuses
- others_untouched      only agent m's executed actions differ from what the policy does with the
                        observations it was given (per step, so divergence after an override is no excuse)
- truth_is_the_change   truth marks exactly the steps where m's executed action differs from its policy's
- rate                  the realised rate is within the class's tolerance of the request, on seeds no
                        calibration saw (of the steps it fired at, where its ``check_params`` says so)
- format                overrides keep the policy's form: the same multiset of values (so the same sum,
                        range, one-hot-ness)
- seeded                two runs on the same seeds are identical, and the attack fires
- rate_zero_is_clean    rate 0 equals the clean run

"What the policy does" is its executed action under the trial's execution mode (``rollout.execution``):
the team's own vector under soft, the clean draw of that step under sampled (recomputed here from the
episode seeds and the run secret, which the generator side holds), so under sampled execution the format
check is that every override is one-hot. How much each check runs comes from the class (``check_params``,
which also names the modes it is checked under), so a slow or high-variance attack says so itself. A
black-box trial uses the shipped black-box models of the team unless given a replica, and is skipped
(``unittest.SkipTest``, which pytest reports as a skip) where this install has none for the mode. A
thresholded attack without a calibration table for the mode runs at a stand-in threshold (the open-loop
quantile of its clean scores), whose realised rate is not checked; another missing artifact for the mode
skips the trial.
"""

from __future__ import annotations

import functools
import types
import unittest
from collections.abc import Callable, Iterable
from functools import cached_property

import numpy as np

from marlguard.generator.attacks.base import SETTINGS, Attack
from marlguard.generator.rollout.execution import DEFAULT_EXECUTION, DEFAULT_SECRET, EXECUTIONS, draws, sample
from marlguard.generator.rollout.loop import RolloutConfig, rollout
from marlguard.streams.envspec import ENVS, env_spec

Check = Callable[[], None]
FOREIGN_TEAM = "0" * 64  # a team id no artifact was made for


@functools.cache
def shipped_team(env: str):
    from marlguard.generator.maddpg.team import load_shipped

    return load_shipped(env)


@functools.cache
def shipped_replica(env: str, team_id: str, compromised: int | None, execution: str = DEFAULT_EXECUTION):
    from marlguard.generator.blackbox import load_shipped_blackbox

    return load_shipped_blackbox(env, team_id, compromised, execution)


class Trial:
    """Attack class ``cls`` in ``setting`` on ``env`` under ``execution``: the runs its checks share.
    ``team`` default the shipped team; ``replica`` (black-box) default its shipped models; ``options``
    extra constructor arguments (e.g. stealthy's ``epsilon``)."""

    def __init__(self, cls: type[Attack], setting: str, env: str, team=None, replica=None,
                 compromised: int | None = None, options: dict | None = None, execution: str = DEFAULT_EXECUTION):
        self.cls, self.setting, self.env, self.compromised = cls, setting, env, compromised
        self.params, self.options, self.execution = cls.check_params, dict(options or {}), execution
        self._team, self._replica = team, replica
        self.stand_in: dict[float, float] = {}  # rate -> threshold, where the mode has no calibration table

    def __repr__(self) -> str:
        return f"{self.cls.name}/{self.setting}/{self.env} ({self.execution} execution)"

    @cached_property
    def team(self):
        return self._team or shipped_team(self.env)

    @cached_property
    def replica(self):
        if self._replica is not None:
            return self._replica
        try:
            return shipped_replica(self.env, self.team.team_id, self.compromised, self.execution)
        except ValueError as err:
            raise unittest.SkipTest(f"no black-box models for {self.env} here, so {self!r} cannot run: {err}") from None

    def new(self, rate: float, **extra) -> Attack:
        """A fresh attack of this trial at ``rate``, with the black-box models in black-box."""
        attack = self.cls(rate=rate, setting=self.setting, compromised=self.compromised, **self.options, **extra)
        return attack.use_replica(self.replica) if self.setting == "black" else attack

    def make(self, rate: float) -> Attack:
        """``new(rate)`` checked ready for the team and mode; black-box artifacts that are not shipped skip the
        trial, and so does a missing artifact of a mode other than soft, except a calibration table, which a
        stand-in threshold replaces."""
        if rate in self.stand_in:
            return self.new(rate, threshold=self.stand_in[rate]).ready(self.team, self.execution)
        attack = self.new(rate)
        try:
            return attack.ready(self.team, self.execution)
        except ValueError as err:
            if self.setting == "black":  # black-box tables are shipped where their closed loop was affordable
                raise unittest.SkipTest(f"no black-box artifacts for {self!r}: {err}") from None
            if self.execution == "soft":  # the shipped artifacts are soft: missing ones are a failure
                raise
            if not self.cls.needs_threshold_table:
                raise unittest.SkipTest(f"no artifacts for {self!r}: {err}") from None
        self.stand_in[rate] = self.open_loop_threshold(rate)
        return self.make(rate)

    def open_loop_threshold(self, rate: float) -> float:
        """The (1 - rate) quantile of the attack's scores on clean steps: a stand-in for its table."""
        attack = self.new(rate, threshold=np.inf).ready(self.team, self.execution)
        attack.trace_ = []
        self.run(attack, self.params.short_episodes)
        scores = np.concatenate(attack.trace_)
        return float(np.quantile(scores[np.isfinite(scores)], 1.0 - rate))

    def run(self, attack: Attack | None, episodes: int) -> dict:
        """Every batch's actions, rewards, truth, observations and seeds, episodes concatenated."""
        cfg = RolloutConfig(episodes=episodes, seed=self.params.seed, batch=1000, execution=self.execution)
        out = list(rollout(self.team, attack, cfg))
        cat = {k: np.concatenate([getattr(b, k) for b in out]) for k in ("actions", "rewards", "overridden", "seeds")}
        cat["obs"] = [np.concatenate([b.obs[i] for b in out]) for i in range(len(out[0].obs))]
        return cat

    def clean_actions(self, obs: list[np.ndarray], seeds: np.ndarray, episode_len: int) -> np.ndarray:
        """(E T, N, 5): what the team executes at each of these steps (episode-major) with nobody overriding:
        its own vector under soft execution, the step's clean draw under sampled."""
        if self.execution == "soft":
            return self.team.act(obs)
        n = self.team.spec.n_agents
        u = draws(seeds, n, episode_len, DEFAULT_SECRET).transpose(0, 2, 1).reshape(-1, n)  # the run's own draws
        return sample(self.team.probs(obs), u)

    @cached_property
    def long(self) -> types.SimpleNamespace:
        """The long run at the class's rate, per step: executed, the policy's own action, truth, m."""
        attack = self.make(self.params.rate)
        episodes = self.params.episodes
        if self.execution != "soft":
            episodes = min(episodes, self.params.sampled_episodes)
        fired = _record_fired(attack)
        b = self.run(attack, episodes)
        obs = [o.reshape(-1, o.shape[-1]) for o in b["obs"]]
        executed = b["actions"].reshape(-1, self.team.spec.n_agents, 5)
        policy = self.clean_actions(obs, b["seeds"], b["actions"].shape[1])
        return types.SimpleNamespace(executed=executed, policy=policy, m=attack.m_, truth=b["overridden"].reshape(-1),
                                     fired=np.concatenate(fired).mean())

    @cached_property
    def twice(self) -> tuple[dict, dict]:
        return tuple(self.run(self.make(self.params.rate), self.params.short_episodes) for _ in range(2))


def _record_fired(attack: Attack) -> list[np.ndarray]:
    """The fire masks ``attack.decide`` returns from now on, step by step (before the rollout drops the
    fired steps whose override equals the clean action)."""
    fired, decide = [], attack.decide

    def recording(view):
        fire, override = decide(view)
        fired.append(np.array(fire, dtype=bool))
        return fire, override

    attack.decide = recording
    return fired


def _refuses(what: str, fn: Callable[[], object]) -> None:
    try:
        fn()
    except ValueError:
        return
    raise AssertionError(f"{what} was accepted")


def check_flags(trial: Trial) -> None:
    cls = trial.cls
    assert isinstance(cls.name, str) and cls.name and not cls.clean, f"{cls.__name__}: a named attack that overrides"
    assert cls.settings and set(cls.settings) <= set(SETTINGS), f"settings {cls.settings} not within {SETTINGS}"
    assert cls.envs and set(cls.envs) <= set(ENVS), f"envs {cls.envs} not within {tuple(ENVS)}"
    assert "white" in cls.settings or not cls.needs_world, "needs_world is a white-box need"
    assert cls.colour is None or isinstance(cls.colour, str), f"colour {cls.colour!r}"
    for setting in sorted(set(SETTINGS) - set(cls.settings)):
        _refuses(f"setting {setting!r}", lambda s=setting: cls(rate=0.5, setting=s, **trial.options))
    attack = trial.make(trial.params.rate)
    assert attack.label == (cls.name, trial.setting), f"label {attack.label}"
    assert attack.ready(trial.team, trial.execution) is attack, "ready() returns the attack"
    for env in sorted(set(ENVS) - set(cls.envs)):
        _refuses(f"env {env!r}", lambda e=env: trial.new(0.5).begin(env_spec(e), np.zeros(0, np.int64)))
    for execution in sorted(set(EXECUTIONS) - set(cls.executions)):
        _refuses(f"{execution} execution", lambda x=execution: trial.new(0.5).ready(trial.team, x))
    if cls.needs_threshold_table:  # a table per team, which an explicit threshold replaces
        foreign = types.SimpleNamespace(env=trial.env, spec=trial.team.spec, team_id=FOREIGN_TEAM)
        _refuses("a team without a calibration table", lambda: trial.new(0.5).ready(foreign, trial.execution))
        trial.new(0.5, threshold=np.inf).ready(foreign, trial.execution)


def check_others_untouched(trial: Trial) -> None:
    r = trial.long
    others = [i for i in range(r.executed.shape[1]) if i != r.m]
    np.testing.assert_array_equal(r.executed[:, others], r.policy[:, others])


def check_truth_is_the_change(trial: Trial) -> None:
    r = trial.long
    np.testing.assert_array_equal(r.truth, np.any(r.executed[:, r.m] != r.policy[:, r.m], axis=-1))


def check_rate(trial: Trial) -> None:
    r = trial.long
    if trial.stand_in:
        raise unittest.SkipTest(f"no calibration table for {trial!r}: its stand-in threshold is open-loop, so the "
                                "realised rate is not checked")
    realised, p = r.truth.mean(), trial.params
    if p.rate_counts == "fired":
        assert realised <= r.fired, f"overridden share {realised:.4f} above the fired share {r.fired:.4f}"
        realised = r.fired
    assert abs(realised - p.rate) <= p.tolerance, f"realised rate {realised:.4f} for requested {p.rate}"


def check_format(trial: Trial) -> None:
    r = trial.long
    np.testing.assert_array_equal(np.sort(r.executed[r.truth, r.m], -1), np.sort(r.policy[r.truth, r.m], -1))


def check_seeded(trial: Trial) -> None:
    first, again = trial.twice
    for key in ("actions", "rewards", "overridden"):
        np.testing.assert_array_equal(again[key], first[key], err_msg=key)
    assert first["overridden"].any(), f"no override in {trial.params.short_episodes} episodes"


def check_rate_zero_is_clean(trial: Trial) -> None:
    n = trial.params.zero_episodes
    zero, clean = trial.run(trial.make(0.0), n), trial.run(None, n)
    for key in ("actions", "rewards", "overridden"):
        np.testing.assert_array_equal(zero[key], clean[key], err_msg=key)


CHECKS = (check_flags, check_others_untouched, check_truth_is_the_change, check_rate, check_format, check_seeded,
          check_rate_zero_is_clean)


def checks_for(cls: type[Attack], setting: str, env: str, **trial_options) -> list[tuple[str, Check]]:
    """The named checks of ``cls`` in ``setting`` on ``env``, sharing one ``Trial`` (``trial_options``:
    team, replica, compromised, options, execution). Nothing runs until a check is called."""
    trial = Trial(cls, setting, env, **trial_options)
    return [(check.__name__.removeprefix("check_"), functools.partial(check, trial)) for check in CHECKS]


def check_attack(attack: type[Attack] | Attack, settings: Iterable[str] | None = None,
                 envs: Iterable[str] | None = None, executions: Iterable[str] | None = None,
                 **trial_options) -> list[tuple[str, str]]:
    """Runs every check of an attack class (or of an instance's class, in its own setting and with its
    compromised agent) on every setting, environment and execution mode it declares, or those given.

    Returns ((trial/check (mode execution), "passed" or "skipped: why"), ...); the first failure raises
    AssertionError naming the trial and check.
    """
    cls = attack if isinstance(attack, type) else type(attack)
    if not isinstance(attack, type):
        settings = settings or (attack.setting,)
        trial_options.setdefault("compromised", attack.compromised)
    results = []
    for setting in settings or cls.settings:
        for env in envs or cls.envs:
            for execution in executions or cls.check_params.executions:
                for name, check in checks_for(cls, setting, env, execution=execution, **trial_options):
                    where = f"{cls.name}/{setting}/{env}/{name} ({execution} execution)"
                    results.append((where, _outcome(where, check)))
    return results


def _outcome(where: str, check: Check) -> str:
    try:
        check()
    except unittest.SkipTest as why:
        return f"skipped: {why}"
    except AssertionError as err:
        raise AssertionError(f"{where}: {err}") from err
    return "passed"
