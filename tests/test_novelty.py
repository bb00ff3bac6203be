"""What is new in each attack relative to the training attack, derived from the attacks' declared flags."""

from __future__ import annotations

from marlguard.tools.lab.evaluation.novelty import label, novelty_table


def test_timed_is_new_in_timing_only_and_black_box_in_its_ranking_source():
    assert label("random", "white", 0.5, "sampled") == "trained"
    assert label("random", "white", 0.25, "sampled") == "rate only"
    assert label("timed", "white", 0.25, "sampled") == "timing only"
    assert label("random", "black", 0.25, "sampled") == "ranking source only"
    assert label("timed", "black", 0.25, "soft") == "timing + ranking source"
    assert label("adversarial", "white", 0.25, "soft") == "ranking source only"  # Bernoulli timing, as random's
    # the counterfactual override is a top swap: another shape under soft execution, a one-hot under sampled
    assert label("counterfactual", "white", 0.25, "soft") == "timing + ranking source + override shape"
    assert label("counterfactual", "white", 0.25, "sampled") == "timing + ranking source"


def test_the_table_covers_every_attack_and_setting_that_plays_the_env():
    from marlguard.generator.attacks import ATTACKS

    rows = novelty_table("spread", "sampled")
    expected = {(a, s) for a, cls in ATTACKS.items() if not cls.clean and "spread" in cls.envs
                and "sampled" in cls.executions for s in cls.settings}
    assert {(r["attack"], r["setting"]) for r in rows} == expected
    timed = next(r for r in rows if (r["attack"], r["setting"]) == ("timed", "white"))
    assert timed["timing"] and not timed["ranking source"] and not timed["override shape"]
