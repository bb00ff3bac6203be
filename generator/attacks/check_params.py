"""What an attack class asks of its conformance checks (``marlguard.generator.attacks.checks``)."""

from __future__ import annotations

from dataclasses import dataclass

from marlguard.generator.rollout.execution import EXECUTIONS
from marlguard.streams.seeds import seed_range


@dataclass(frozen=True)
class CheckParams:
    """Per-class parameters of the conformance suite, set by the class as ``check_params``.

    ``rate`` the requested rate of the checked runs (within reach, far from both trivial ends);
    ``episodes`` of the long run whose realised rate must lie within ``tolerance`` of ``rate`` (an attack
    that takes over whole episodes needs many: the timed attack's per-episode rates have a standard deviation
    of about 0.37, so 3000 episodes give a standard error of 0.007); ``short_episodes`` of the two runs that
    must reproduce each other; ``zero_episodes`` of the rate-0 run that must equal the clean one; ``seed``
    the first episode seed (default: beyond the detector test episodes, never seen by a calibration);
    ``slow_settings`` the settings whose runs are too slow for the default test selection (marked slow);
    ``executions`` the execution modes it is checked under (``rollout.execution``), with ``sampled_episodes``
    capping the long run of the modes other than soft (their form and truth need fewer); ``rate_counts`` what
    the requested rate is a share of: "overridden" steps (truth), or "fired" steps, the steps the attack
    controls, for an attack whose override can equal the clean action (its truth is then a subset).
    """

    rate: float = 0.25
    episodes: int = 3000
    tolerance: float = 0.02
    short_episodes: int = 60
    zero_episodes: int = 20
    seed: int = seed_range("detector_test").start + 500_000
    slow_settings: tuple[str, ...] = ()
    executions: tuple[str, ...] = EXECUTIONS
    sampled_episodes: int = 1000
    rate_counts: str = "overridden"
