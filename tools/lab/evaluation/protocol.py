"""The detector evaluation protocol: a model set tested on every attack x setting x rate, beside the paper's
Table 3.

The supervised models of the shipped sets saw clean + randomly-timed white-box 50 % episodes only, so every
other cell measures generalisation. Each cell gets its own test episodes from the detector_test seed range
(disjoint from training and validation), plus one clean test set whose false-positive rate every cell
reports; thresholds are the model set's (calibrated on clean validation data). Seed allocation:

    clean test episodes    detector_test start + k                        k = 0 .. episodes - 1
    cell c (plan order)    detector_test start + (c + 1) * CELL_SEED_STRIDE + k

so a cell's episodes depend only on its position in the plan. A cell the generator refuses (an attack
without that setting, a rate its calibration table cannot reach) is reported as not run, with the reason.
"""

from __future__ import annotations

import json
import logging
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from marlguard.streams.errors import MarlguardError, UsageError

logger = logging.getLogger(__name__)

DEFAULT_RATES = (0.25, 0.5, 0.75, 1.0)
CELL_SEED_STRIDE = 10_000  # episodes of cell k start at detector_test + (k + 1) * stride

Cell = tuple[str, str, float]  # (attack, setting, rate)
Progress = Callable[..., None]  # (stage, units done since the last call, total units of the stage, note="")


@dataclass
class EvaluationConfig:
    """One evaluation. ``models`` None: the shipped set of ``env``; ``attacks`` None: every registered attack
    that plays ``env``; ``keep_data`` a folder that keeps the generated test datasets (None: a temporary
    one); ``out`` a folder for evaluation.json and evaluation.md (None: nothing written)."""

    env: str = "spread"
    models: str | None = None
    episodes: int = 400  # test episodes per cell, and in the clean test set
    attacks: tuple[str, ...] | None = None
    settings: tuple[str, ...] = ("white", "black")
    rates: tuple[float, ...] = DEFAULT_RATES
    keep_data: str | Path | None = None
    out: str | Path | None = None


@dataclass
class Evaluation:
    """``result`` is what evaluation.json holds; ``text`` the printed report (Table 3, every metric, the
    sequential detector, the cells not run); ``written`` the files written."""

    result: dict
    text: str
    written: list[Path] = field(default_factory=list)


def plan(env: str, attacks: list[str] | None, settings: list[str], rates: list[float]) -> list[Cell]:
    """The cells of an evaluation or sweep, in registry order: every attack that plays ``env`` (or those of
    ``attacks``) x each of ``settings`` it offers x ``rates``."""
    from marlguard.generator.attacks import ATTACKS

    cells = []
    for name, cls in ATTACKS.items():
        if name == "none" or (attacks and name not in attacks) or env not in cls.envs:
            continue
        cells += [(name, s, r) for s in settings if s in cls.settings for r in rates]
    return cells


def evaluate(cfg: EvaluationConfig, progress: Progress | None = None) -> Evaluation:
    """Generates the clean test set and every cell's test episodes, scores them as one with the model set,
    reports; writes evaluation.json / .md into ``cfg.out`` when given. UsageError: no clean test set."""
    from marlguard.detector.modelsets.model_set import load_model_set
    from marlguard.detector.modelsets.shipped import shipped_model_set_dir
    from marlguard.streams.seeds import seed_range

    ms = load_model_set(cfg.models or shipped_model_set_dir(cfg.env))
    cells = plan(cfg.env, list(cfg.attacks) if cfg.attacks else None, list(cfg.settings), list(cfg.rates))
    base = seed_range("detector_test").start
    tell = progress or (lambda stage, n, total: None)
    with tempfile.TemporaryDirectory(prefix="marlguard-evaluate-") as tmp:
        folder = Path(cfg.keep_data or tmp)
        folder.mkdir(parents=True, exist_ok=True)
        clean, why = cell_dataset(cfg.env, None, cfg.episodes, base, folder)
        if clean is None:
            raise UsageError(f"the clean test episodes could not be generated: {why}")
        datasets, skipped = [clean], []
        for k, cell in enumerate(cells):
            path, why = cell_dataset(cfg.env, cell, cfg.episodes, base + (k + 1) * CELL_SEED_STRIDE, folder)
            (datasets.append(path) if path else skipped.append((cell, why)))
            tell("generate test cells", 1, len(cells))
        result, text = score_and_report(ms, datasets, skipped, progress)
    written = write(Path(cfg.out), cfg.env, result) if cfg.out is not None else []
    return Evaluation(result, text, written)


def cell_dataset(env: str, cell: Cell | None, episodes: int, seed: int, folder: Path) -> tuple[Path | None, str]:
    """(the dataset of one cell's test episodes, "") or (None, why the generator refused the cell);
    ``cell`` None: clean episodes."""
    from marlguard.tools.lab.generate import GenerateConfig, generate_dataset

    attack, setting, rate = cell or ("none", "white", 0.0)
    path = folder / f"{env}-{attack}-{setting}-{rate:g}.parquet"
    cfg = GenerateConfig(env=env, attack=attack, setting=setting, rate=rate, episodes=episodes, seed=seed,
                         run=f"{attack}-{setting}-{int(round(rate * 100))}", out=path)
    try:
        generate_dataset(cfg)
    except MarlguardError as err:
        logger.debug("not run: %s/%s at %g: %s", attack, setting, rate, err)
        return None, str(err)
    return path, ""


class _Bar:
    """The ``bar`` score_dataset advances, as calls of ``progress``."""

    def __init__(self, progress: Progress | None, total: int):
        self.progress, self.total = progress, total

    def update(self, n: int) -> None:
        if self.progress is not None:
            self.progress("score", n, self.total)


def score_and_report(ms, paths: list[Path], skipped: list, progress: Progress | None = None) -> tuple[dict, str]:
    """(the evaluation's result, its printed report) of the test datasets ``paths`` scored as one."""
    from marlguard.detector.offline.scoring import score_dataset, truth_report
    from marlguard.streams.datasets.dataset import concat_datasets, read_dataset

    ds = concat_datasets([read_dataset(p) for p in paths])
    scores, flags, attributed, w = score_dataset(ds, ms, _Bar(progress, len(ds)))
    rows, seq, text = truth_report(ds, w, scores, flags, attributed, ms)
    lines = [text] + [f"not run: {attack}/{setting} at {rate:.0%}: {why}" for (attack, setting, rate), why in skipped]
    result = {"model_set": ms.id, "team_id": ms.team_id, "steps": rows, "sequential": seq,
              "skipped": [{"attack": c[0], "setting": c[1], "rate": c[2], "why": why} for c, why in skipped]}
    return result, "\n".join(lines)


def write(out: Path, env: str, result: dict) -> list[Path]:
    """evaluation.json and evaluation.md (our Table 3 beside the paper's, every metric) into ``out``."""
    from marlguard.tools.lab.evaluation.report import markdown

    out.mkdir(parents=True, exist_ok=True)
    (out / "evaluation.json").write_text(json.dumps(result, indent=1) + "\n")
    (out / "evaluation.md").write_text(markdown(env, result))
    return [out / "evaluation.json", out / "evaluation.md"]
