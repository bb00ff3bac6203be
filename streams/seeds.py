"""Disjoint seed ranges: each purpose draws episode seeds from its own block, so no data is reused.

A dataset's metadata names its range; :func:`range_of` tells which range a seed belongs to.

Inside a range, work that needs a block of its own takes a **named slice** declared in ``_LAYOUT`` below
(``seed_range("detector_test/clean")``), never an offset added in place: the layout of every range is in
this one table, slices of one range are checked disjoint when this module is imported, and asking a slice
for more seeds than it holds (:meth:`SeedRange.take`, :meth:`SeedRange.cell`) is a UsageError that names
the slice and what the request would run into, instead of silently reusing another purpose's episodes.
"""

from __future__ import annotations

from dataclasses import dataclass

from marlguard.streams.errors import UsageError

BLOCK = 1_000_000


@dataclass(frozen=True)
class SeedRange:
    """Seeds ``start`` .. ``stop - 1``; ``cell_size`` > 0 divides it into equal cells (:meth:`cell`)."""

    name: str
    start: int
    stop: int
    cell_size: int = 0

    def __len__(self) -> int:
        return self.stop - self.start

    def seed(self, i: int) -> int:
        """The i-th seed of this range; IndexError once the range is used up."""
        if not 0 <= i < len(self):
            raise IndexError(f"seed index {i} outside the {self.name} range of {len(self)} seeds")
        return self.start + i

    def __contains__(self, seed: int) -> bool:
        return self.start <= seed < self.stop

    def slice(self, name: str, offset: int, length: int, cell_size: int = 0) -> SeedRange:
        """The sub-range ``<self>/<name>`` of seeds start + offset .. start + offset + length - 1; a
        UsageError if it runs past this range or overlaps another named slice of it."""
        full = f"{self.name}/{name}"
        if offset < 0 or length < 1 or offset + length > len(self):
            raise UsageError(f"seed slice {full} (offsets {offset:,}..{offset + length - 1:,}) runs past the "
                             f"end of {self.name} ({len(self):,} seeds)")
        new = SeedRange(full, self.start + offset, self.start + offset + length, cell_size)
        for other in slices_of(self.name):
            if other.name != full and other.start < new.stop and new.start < other.stop:
                raise UsageError(f"seed slice {full} ({new.start:,}..{new.stop - 1:,}) overlaps {other.name} "
                                 f"({other.start:,}..{other.stop - 1:,})")
        return new

    def take(self, n: int, first: int = 0) -> SeedRange:
        """Seeds first .. first + n - 1 of this range as a range of their own; a UsageError naming this
        range and its neighbour when they do not all lie inside it."""
        if n < 0 or first < 0 or first + n > len(self):
            raise UsageError(f"{n:,} seeds from index {first:,} of {self.name} run past its {len(self):,} "
                             f"seeds into {_neighbour(self)}")
        return SeedRange(f"{self.name}[{first}:{first + n}]", self.start + first, self.start + first + n)

    def seeds(self, n: int, first: int = 0) -> list[int]:
        """The seeds of episodes first .. first + n - 1 (checked as :meth:`take`)."""
        block = self.take(n, first)
        return list(range(block.start, block.stop))

    def cell(self, k: int, n: int) -> SeedRange:
        """The first ``n`` seeds of cell ``k`` (cell k starts at start + k * cell_size); a UsageError
        naming both cells when ``n`` would run into cell k + 1, or past this range."""
        if self.cell_size < 1:
            raise UsageError(f"seed range {self.name} is not divided into cells")
        cells = len(self) // self.cell_size
        if not 0 <= k < cells:
            raise UsageError(f"cell {k} of {self.name} does not exist: it has {cells} cells of "
                             f"{self.cell_size:,} seeds, and {_neighbour(self)} follows")
        if n > self.cell_size:
            after = f"cell {k + 1} of {self.name}" if k + 1 < cells else _neighbour(self)
            raise UsageError(f"{n:,} episodes do not fit in cell {k} of {self.name} ({self.cell_size:,} seeds): "
                             f"they would overlap {after}")
        return self.take(n, k * self.cell_size)


_NAMES = (
    "team_training",  # MADDPG training episodes
    "team_evaluation",  # the shipped teams' clean metrics
    "reconnaissance",  # black-box attacker's observation episodes
    "attack_calibration",  # closed-loop thresholds of the timed / counterfactual attacks
    "detector_train",
    "detector_validation",  # thresholds are calibrated here, never on test data
    "detector_test",
    "sweeps",  # attack x setting x rate grids
    "demo",
    "adversary_training",  # the adversarial policy's white-box training episodes
)
SEED_RANGES: dict[str, SeedRange] = {
    name: SeedRange(name, (k + 1) * BLOCK, (k + 2) * BLOCK) for k, name in enumerate(_NAMES)
}

# range -> (slice, offset, length, cell size): the layout of each range that is shared by several purposes.
_LAYOUT: dict[str, tuple[tuple[str, int, int, int], ...]] = {
    "team_training": (
        ("training", 0, 900_000, 0),  # seed(config seed) seeds the generator of training resets
        ("validation", 900_000, 100_000, 0),  # periodic evaluations that pick the best checkpoint
    ),
    "reconnaissance": (
        ("fit", 0, 20_000, 0),  # `marlguard recon`: training then held-out episodes, and later checks
        ("adversary_starts", 20_000, 780_000, 0),  # first observations of imagined adversary episodes
        ("counterfactual_check", 800_000, 100_000, 0),  # black-box vs white-box counterfactual agreement
        ("bench", 900_000, 100_000, 0),  # `marlguard bench` black-box speed
    ),
    "detector_train": (
        ("clean", 0, 100_000, 0),  # the shipped model sets' clean training episodes
        ("attacked", 100_000, 900_000, 100_000),  # cell k: attacked episodes with compromised agent k
    ),
    "detector_validation": (
        ("clean", 0, 100_000, 0),  # the shipped model sets' clean validation episodes (thresholds)
        ("attacked", 100_000, 900_000, 100_000),  # cell k: attacked episodes that choose a set's primary
    ),
    "detector_test": (
        ("clean", 0, 10_000, 0),  # `marlguard evaluate`: the clean test set every cell reports against
        ("cells", 10_000, 490_000, 10_000),  # `marlguard evaluate`: cell k of its attack x setting x rate grid
        ("tests", 500_000, 500_000, 0),  # the test suite's and detector/RESULTS.md's own test episodes
    ),
    "demo": (
        ("runs", 0, 400_000, 10_000),  # `marlguard generate`'s default and the demo's generator k in cell k
        ("bench_warmup", 400_000, 100_000, 0),  # `marlguard bench`: detector warm-up episodes
        ("bench_live", 500_000, 100_000, 0),  # `marlguard bench`: live detector load
        ("bench_models_clean", 600_000, 100_000, 0),  # `marlguard bench`: per-model speed, clean
        ("bench_models_attacked", 700_000, 100_000, 0),  # `marlguard bench`: per-model speed, attacked
        ("bench_offline", 800_000, 200_000, 0),  # `marlguard bench`: offline scoring
    ),
    "adversary_training": (
        ("training", 0, 500_000, 0),  # the range's start seeds white-box training starts
        ("damage", 500_000, 500_000, 0),  # `marlguard train-adversary`: the trained policy's measured damage
    ),
}
SEED_SLICES: dict[str, SeedRange] = {}


def slices_of(name: str) -> list[SeedRange]:
    """The named slices of range ``name`` declared so far, in order."""
    return [s for s in SEED_SLICES.values() if s.name.rsplit("/", 1)[0] == name]


def _declare() -> None:
    for parent, parts in _LAYOUT.items():
        for name, offset, length, cell_size in parts:
            s = SEED_RANGES[parent].slice(name, offset, length, cell_size)  # checked against those before
            SEED_SLICES[s.name] = s


def _neighbour(r: SeedRange) -> str:
    """What follows ``r``: the named slice or range holding seed r.stop, or the end of the parent range."""
    parent = r.name.split("/")[0].split("[")[0]
    after = [s for s in SEED_SLICES.values() if r.stop in s and s.name.startswith(parent + "/")]
    if after:
        return after[0].name
    if r.stop in SEED_RANGES[parent]:
        return f"the unassigned seeds of {parent}"
    following = range_of(r.stop)
    return f"the {following.name} range" if following else f"the end of the {parent} range"


def seed_range(name: str) -> SeedRange:
    """A range (``"detector_test"``) or a named slice of one (``"detector_test/clean"``)."""
    found = SEED_RANGES.get(name) or SEED_SLICES.get(name)
    if found is None:
        raise UsageError(f"unknown seed range {name!r}; known: {', '.join([*SEED_RANGES, *SEED_SLICES])}")
    return found


def range_of(seed: int) -> SeedRange | None:
    """The range a seed belongs to, or None."""
    return next((r for r in SEED_RANGES.values() if seed in r), None)


def slice_of(seed: int) -> SeedRange | None:
    """The named slice a seed belongs to, or None."""
    return next((s for s in SEED_SLICES.values() if seed in s), None)


_declare()
