"""The attack conformance suite (``marlguard.generator.attacks.checks``) on every registered attack: one test
per attack x setting x environment x execution mode it declares x check (soft ids as before, sampled ones
with "-sampled"). The checks of one attack x setting x environment x mode share its runs, made once; how long they run is the class's own ``check_params`` (the black-box attacks that
roll candidates through the learned models at every step, 17-30 s a case here, run with the slow tests)."""

from __future__ import annotations

import pytest

from marlguard.generator.attacks import ATTACKS
from marlguard.generator.attacks.checks import checks_for

# Measured shortfalls, kept visible rather than hidden (non-strict: a recalibration that fixes one shows as XPASS).
KNOWN: dict[str, str] = {}


def cases():
    for name, cls in ATTACKS.items():
        if cls.clean:
            continue
        for setting in cls.settings:
            marks = [pytest.mark.slow] if setting in cls.check_params.slow_settings else []
            for env in cls.envs:
                for execution in cls.check_params.executions:
                    mode = "" if execution == "soft" else f"-{execution}"
                    for check_name, check in checks_for(cls, setting, env, execution=execution):
                        case = f"{name}-{setting}-{env}{mode}-{check_name}"
                        known = [pytest.mark.xfail(reason=KNOWN[case], strict=False)] if case in KNOWN else []
                        yield pytest.param(check, id=case, marks=marks + known)


@pytest.mark.parametrize("check", list(cases()))
def test_attack_conforms(check):
    check()


def test_a_third_party_attack_registers_in_one_line_passes_the_suite_and_runs(monkeypatch):
    from marlguard.generator.attacks import make_attack
    from marlguard.generator.attacks.checks import check_attack, shipped_team
    from marlguard.generator.rollout.loop import RolloutConfig, rollout
    from marlguard.tools.lab.evaluation.protocol import plan
    from marlguard.tools.lab.sweep.plots import attack_colours
    from tests.examples.toy_attack import Mirror

    assert "mirror" not in ATTACKS  # not registered by default
    monkeypatch.setitem(ATTACKS, Mirror.name, Mirror)
    results = check_attack(Mirror)
    assert len(results) == 2 * 2 * 2 * 7, results
    # every trial passes: black-box models are shipped for both execution modes
    for where, outcome in results:
        assert outcome == "passed", (where, outcome)
    batch = next(rollout(shipped_team("spread"), make_attack("mirror", 0.5), RolloutConfig(episodes=8, batch=8)))
    assert (batch.attack, batch.setting) == ("mirror", "white") and 0.3 < batch.overridden.mean() < 0.7
    # the lists derived from the registry have it: evaluation plans, plot colours (a free one)
    assert ("mirror", "black", 0.5) in plan("deception", None, ["white", "black"], [0.5])
    colours = attack_colours()
    assert colours["mirror"] not in {c for name, c in colours.items() if name != "mirror"}


def test_the_suite_catches_an_override_that_gives_itself_away_by_form():
    import numpy as np

    from marlguard.generator.attacks.checks import check_attack
    from tests.examples.toy_attack import Mirror

    class Loud(Mirror):
        name = "loud"

        def decide(self, view):
            fire, _ = super().decide(view)
            return fire, np.eye(5, dtype=np.float32)[np.argmin(view.executed[:, self.m_], axis=-1)]

    with pytest.raises(AssertionError, match="loud/white/spread/format"):
        check_attack(Loud, settings=["white"], envs=["spread"])
