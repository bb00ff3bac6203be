"""Named seed slices: the seeds of each are exactly those of the offsets they replace, they are disjoint, and
asking one for more than it holds is an error naming both sides instead of a silent overlap."""

from __future__ import annotations

import subprocess

import pytest

from marlguard.streams import seeds
from marlguard.streams.errors import UsageError
from marlguard.streams.seeds import SEED_RANGES, SEED_SLICES, seed_range
from tests.conftest import marlguard


def _old(name: str) -> int:
    return SEED_RANGES[name].start


# (slice, its first seed by the expression the code used before named slices)
OLD_FIRST_SEEDS = {
    "team_training/training": SEED_RANGES["team_training"].seed(0),  # train.py: seed_range(...).seed(cfg.seed)
    "team_training/validation": SEED_RANGES["team_training"].seed(900_000),  # train.py VALIDATION_OFFSET
    "reconnaissance/fit": SEED_RANGES["reconnaissance"].seed(0),  # recon.collect(first=0)
    "reconnaissance/adversary_starts": SEED_RANGES["reconnaissance"].seed(20_000),  # RECON_FIRST
    "reconnaissance/counterfactual_check": SEED_RANGES["reconnaissance"].seed(800_000),  # cf_check first=800_000
    "reconnaissance/bench": SEED_RANGES["reconnaissance"].seed(900_000),  # bench collect(first=900_000)
    "detector_train/clean": _old("detector_train"),  # ship_model_sets: train
    "detector_train/attacked": _old("detector_train") + 100_000,  # ship_model_sets: train + 100_000 (k + 1)
    "detector_validation/clean": _old("detector_validation"),  # ship_model_sets: validation (the range's start)
    "detector_validation/attacked": _old("detector_validation") + 100_000,  # ship_model_sets: primary choice (new)
    "detector_test/clean": _old("detector_test"),  # evaluate: base
    "detector_test/cells": _old("detector_test") + 10_000,  # evaluate: base + (k + 1) CELL_SEED_STRIDE
    "detector_test/tests": _old("detector_test") + 500_000,  # tests/test_attack_conformance.py's SEED
    "demo/runs": 9_000_000,  # demo: 9_000_000 + 10_000 k; generate's default seed_range("demo").start
    "demo/bench_warmup": 9_400_000,
    "demo/bench_live": 9_500_000,
    "demo/bench_models_clean": 9_600_000,
    "demo/bench_models_attacked": 9_700_000,
    "demo/bench_offline": 9_800_000,
    "adversary_training/training": _old("adversary_training"),  # the white-box start generator's entropy
    "adversary_training/damage": _old("adversary_training") + 500_000,  # train-adversary's measured damage
}


def test_every_named_slice_starts_where_its_old_offset_did():
    assert set(OLD_FIRST_SEEDS) == set(SEED_SLICES)
    for name, first in OLD_FIRST_SEEDS.items():
        assert seed_range(name).start == first, name


def test_cells_and_blocks_give_the_old_seeds():
    test, train, recon = (SEED_RANGES[n] for n in ("detector_test", "detector_train", "reconnaissance"))
    for k in range(44):  # the most cells `marlguard evaluate` has (deception)
        assert seed_range("detector_test/cells").cell(k, 400).start == test.start + (k + 1) * 10_000
    for k in range(3):
        assert seed_range("detector_train/attacked").cell(k, 2933).start == train.start + 100_000 * (k + 1)
    for k in range(4):
        assert seed_range("demo/runs").cell(k, 30).start == 9_000_000 + 10_000 * k
    assert seed_range("team_training/training").seed(7) == SEED_RANGES["team_training"].seed(7)
    assert seed_range("team_training/validation").seeds(3) == [SEED_RANGES["team_training"].seed(900_000 + k)
                                                               for k in range(3)]
    assert seed_range("reconnaissance/counterfactual_check").seeds(2) == [recon.seed(800_000), recon.seed(800_001)]
    assert seed_range("reconnaissance/fit").take(64, 8400).start == recon.seed(8400)


def test_slices_are_disjoint_and_inside_their_range():
    by_start = sorted(SEED_SLICES.values(), key=lambda s: s.start)
    for a, b in zip(by_start, by_start[1:], strict=False):
        assert a.stop <= b.start, (a.name, b.name)
    for s in by_start:
        parent = SEED_RANGES[s.name.split("/")[0]]
        assert parent.start <= s.start < s.stop <= parent.stop, s.name
        assert seeds.slice_of(s.start) is s and seeds.range_of(s.start) is parent
        assert not s.cell_size or len(s) % s.cell_size == 0, s.name


def test_more_episodes_than_a_slice_holds_is_an_error_naming_both():
    with pytest.raises(UsageError, match="detector_test/clean.*detector_test/cells"):
        seed_range("detector_test/clean").take(10_001)
    with pytest.raises(UsageError, match="cell 0 of detector_test/cells.*cell 1 of detector_test/cells"):
        seed_range("detector_test/cells").cell(0, 10_001)  # `evaluate --episodes` above the stride
    with pytest.raises(UsageError, match="cell 48 of detector_test/cells.*detector_test/tests"):
        seed_range("detector_test/cells").cell(48, 10_001)
    with pytest.raises(UsageError, match="cell 49 of detector_test/cells does not exist.*detector_test/tests"):
        seed_range("detector_test/cells").cell(49, 1)
    with pytest.raises(UsageError, match="reconnaissance/fit.*reconnaissance/adversary_starts"):
        seed_range("reconnaissance/fit").take(10, 19_995)
    with pytest.raises(UsageError, match="sweeps.*the demo range"):
        seed_range("sweeps").take(seeds.BLOCK + 1)
    with pytest.raises(UsageError, match="team_training/validation.*team_evaluation"):
        seed_range("team_training/validation").seeds(100_001)


def test_a_new_slice_may_not_overlap_a_named_one_or_leave_its_range():
    with pytest.raises(UsageError, match="detector_test/mine.*overlaps detector_test/clean"):
        SEED_RANGES["detector_test"].slice("mine", 5_000, 10_000)
    with pytest.raises(UsageError, match="detector_test/mine.*runs past the end of detector_test"):
        SEED_RANGES["detector_test"].slice("mine", 999_000, 2_000)
    free = SEED_RANGES["sweeps"].slice("mine", 10, 20)
    assert (free.name, free.start, len(free)) == ("sweeps/mine", SEED_RANGES["sweeps"].start + 10, 20)
    with pytest.raises(UsageError, match="not divided into cells"):
        free.cell(0, 1)


def test_unknown_names_are_usage_errors():
    with pytest.raises(UsageError, match="unknown seed range 'nope'.*detector_test/clean"):
        seed_range("nope")


def test_recon_refuses_episodes_past_its_slice_before_playing_any():
    from marlguard.generator.blackbox import collect
    from marlguard.generator.maddpg.team import load_shipped

    with pytest.raises(UsageError, match="reconnaissance/fit"):
        collect(load_shipped("spread"), 30_000)


def test_evaluate_with_more_episodes_than_a_cell_holds_fails_in_one_line():
    res = subprocess.run(marlguard("evaluate", "--env", "deception", "--episodes", "10001", "--attacks", "random",
                                   "--settings", "white", "--rates", "0.5"), capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert "detector_test/clean" in res.stderr and "detector_test/cells" in res.stderr
