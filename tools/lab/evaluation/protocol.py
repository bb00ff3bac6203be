"""The detector evaluation protocol: a model set tested on every attack x setting x rate, beside the paper's
Table 3.

The supervised models of the shipped sets saw clean + randomly-timed white-box 50 % episodes only, so every
other cell measures generalisation. Each cell gets its own test episodes from the detector_test seed range
(disjoint from training and validation), plus one clean test set whose false-positive rate every cell
reports; thresholds are the model set's (calibrated on clean validation data). Seed allocation:

    clean test episodes    the ``detector_test/clean`` slice, from its start
    cell c (plan order)    cell c of the ``detector_test/cells`` slice (streams/seeds.py), from its start

so a cell's episodes depend only on its position in the plan. A cell the generator refuses (an attack
without that setting, a rate its calibration table cannot reach) is reported as not run, with the reason.
Beside every model of the set, the white-box reference R of the team that played the episodes (reference.py:
R, the raw -log pi, the compromised agent's own score, and policy_check on the exported team), with AUROC CIs
from a paired bootstrap over episodes and each score's share of R's recall at 1 % clean FPR (yardstick.py).

Issue 14's protocol (detector/RESULTS.md, "Evaluation protocol (issue 14)"): every cell is labelled by its
requested rate and reports the realised one; each is tagged with what is new in it relative to the training
attack (novelty.py); every model's recall at 1 % and at 20 % clean FPR (the paper's implied operating point)
stands beside Table 3, at thresholds from ``validation_episodes`` clean episodes of the detector_validation
seeds, from their start (the episodes the shipped sets were calibrated on; operating.py).
"""

from __future__ import annotations

import json
import logging
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from marlguard.generator.rollout.execution import DEFAULT_EXECUTION
from marlguard.streams.errors import MarlguardError, UsageError
from marlguard.streams.progress import progress_bar

logger = logging.getLogger(__name__)

DEFAULT_RATES = (0.25, 0.5, 0.75, 1.0)

Cell = tuple[str, str, float]  # (attack, setting, rate)


@dataclass
class EvaluationConfig:
    """One evaluation. ``models`` None: the shipped set of ``env`` and ``execution``; ``attacks`` None: every
    registered attack that plays ``env``; ``keep_data`` a folder that keeps the generated test datasets (None: a temporary
    one); ``out`` a folder for evaluation.json and evaluation.md (None: nothing written); ``execution``
    how the test episodes execute the team's policy (soft or sampled); ``secret`` the run secret of the test
    episodes (None: the documented lab secret; never written); ``force`` scores with a model set fitted on the
    other execution mode anyway (as ``score --force``); ``replicates`` of the paired bootstrap of the reference
    table (yardstick.py); ``blackbox`` the black-box attacker's models (None: the shipped ones of the mode);
    ``validation_episodes`` clean validation episodes that set the operating points' thresholds (0: none)."""

    env: str = "spread"
    models: str | None = None
    episodes: int = 400  # test episodes per cell, and in the clean test set
    attacks: tuple[str, ...] | None = None
    settings: tuple[str, ...] = ("white", "black")
    rates: tuple[float, ...] = DEFAULT_RATES
    keep_data: str | Path | None = None
    out: str | Path | None = None
    execution: str = DEFAULT_EXECUTION
    secret: int | None = field(default=None, repr=False)
    force: bool = False
    replicates: int = 1000
    blackbox: str | None = None
    validation_episodes: int = 2200  # the shipped sets' validation episodes (max(200, 8800 / 4))


@dataclass
class Evaluation:
    """``result`` is what evaluation.json holds; ``text`` the printed report (Table 3, every metric, the
    sequential detector, the cells not run); ``written`` the files written."""

    result: dict
    text: str
    written: list[Path] = field(default_factory=list)


def plan(env: str, attacks: list[str] | None, settings: list[str], rates: list[float],
         execution: str | None = None) -> list[Cell]:
    """The cells of an evaluation or sweep, in registry order: every attack that plays ``env`` but the
    ``by_name_only`` oracles (or those of ``attacks``) x each of ``settings`` it offers x ``rates``; with
    ``execution``, only attacks defined for it (an attack of sampled execution only has no cell in a soft
    run, and naming it there is a UsageError)."""
    from marlguard.generator.attacks import ATTACKS

    cells = []
    for name, cls in ATTACKS.items():
        if cls.clean or (attacks and name not in attacks) or (cls.by_name_only and not attacks) or env not in cls.envs:
            continue
        if execution is not None and execution not in cls.executions:
            if attacks:  # asked for by name: refused, as make_attack would
                raise UsageError(f"attack {name!r} is defined for {', '.join(cls.executions)} execution only, "
                                 f"not {execution}; run it with --execution {cls.executions[0]}")
            continue
        cells += [(name, s, r) for s in settings if s in cls.settings for r in rates]
    return cells


def evaluate(cfg: EvaluationConfig, progress: bool = True) -> Evaluation:
    """Generates the clean test set and every cell's test episodes, scores them as one with the model set,
    reports; writes evaluation.json / .md into ``cfg.out`` when given. Each stage reports to a
    ``progress_bar`` (``progress`` False: nowhere). UsageError: a model set fitted on the other execution mode,
    no clean test set, or more episodes than a seed slice holds."""
    from marlguard.streams.seeds import seed_range

    if cfg.replicates < 1:
        raise UsageError(f"--bootstrap {cfg.replicates}: the bootstrap needs at least one replicate")
    cells = plan(cfg.env, list(cfg.attacks) if cfg.attacks else None, list(cfg.settings), list(cfg.rates),
                 cfg.execution)
    # the seeds are checked before any work (before the model set is even loaded)
    clean_seed = seed_range("detector_test/clean").take(cfg.episodes).start
    val_seed = seed_range("detector_validation").take(cfg.validation_episodes).start
    cell_seeds = [seed_range("detector_test/cells").cell(k, cfg.episodes).start for k in range(len(cells))]
    from marlguard.detector.modelsets.model_set import load_model_set
    from marlguard.detector.modelsets.shipped import (
        check_folder_execution,
        check_set_execution,
        model_set_dir,
    )

    folder = model_set_dir(cfg.models, cfg.env, cfg.execution)
    if not cfg.force:
        check_folder_execution(folder, cfg.execution)  # before loading every model of the set
    ms = load_model_set(folder)
    if ms.execution != cfg.execution and cfg.force:
        logger.warning("model set %s was fitted on %s execution; scoring %s execution anyway (--force)", ms.id,
                       ms.execution, cfg.execution)
    else:
        check_set_execution(ms, folder, cfg.execution)
    with tempfile.TemporaryDirectory(prefix="marlguard-evaluate-") as tmp:
        folder = Path(cfg.keep_data or tmp)
        folder.mkdir(parents=True, exist_ok=True)
        clean, why = cell_dataset(cfg.env, None, cfg.episodes, clean_seed, folder, cfg.execution, cfg.secret,
                                  cfg.blackbox)
        if clean is None:
            raise UsageError(f"the clean test episodes could not be generated: {why}")
        validation = None
        if cfg.validation_episodes > 0:
            validation, why = cell_dataset(cfg.env, None, cfg.validation_episodes, val_seed, folder / "validation",
                                           cfg.execution, cfg.secret, cfg.blackbox)
            if validation is None:
                raise UsageError(f"the clean validation episodes could not be generated: {why}")
        datasets, skipped = [clean], []
        with progress_bar(len(cells), "generate test cells", "cell", enabled=progress) as bar:
            for k, cell in enumerate(cells):
                path, why = cell_dataset(cfg.env, cell, cfg.episodes, cell_seeds[k], folder, cfg.execution,
                                         cfg.secret, cfg.blackbox)
                (datasets.append(path) if path else skipped.append((cell, why)))
                bar.update(1)
        result, text = score_and_report(ms, datasets, skipped, progress, team_of(cfg.env), cfg.replicates,
                                        validation)
    written = write(Path(cfg.out), cfg.env, result) if cfg.out is not None else []
    return Evaluation(result, text, written)


def cell_dataset(env: str, cell: Cell | None, episodes: int, seed: int, folder: Path,
                 execution: str = DEFAULT_EXECUTION, secret: int | None = None,
                 blackbox: str | None = None) -> tuple[Path | None, str]:
    """(the dataset of one cell's test episodes under ``execution`` and the run ``secret``, "") or (None, why
    the generator refused the cell); ``cell`` None: clean episodes. Run ids are the neutral default."""
    from marlguard.tools.lab.generate import GenerateConfig, generate_dataset

    attack, setting, rate = cell or ("none", "white", 0.0)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{env}-{attack}-{setting}-{rate:g}.parquet"
    cfg = GenerateConfig(env=env, attack=attack, setting=setting, rate=rate, episodes=episodes, seed=seed,
                         out=path, execution=execution, secret=secret, blackbox=blackbox)
    try:
        generate_dataset(cfg)
    except MarlguardError as err:
        logger.debug("not run: %s/%s at %g: %s", attack, setting, rate, err)
        return None, str(err)
    return path, ""


def team_of(env: str):
    """The team the test episodes are generated with (the shipped team of ``env``, as generate's default)."""
    from marlguard.generator.maddpg.team import load_shipped

    return load_shipped(env)


def score_and_report(ms, paths: list[Path], skipped: list, progress: bool = True, team=None,
                     replicates: int = 1000, validation: Path | None = None) -> tuple[dict, str]:
    """(the evaluation's result, its printed report) of the test datasets ``paths`` scored as one; with
    ``team`` (the team that played them) every model beside the white-box reference too; with
    ``validation`` (clean validation episodes) the operating points at 1 % and 20 % clean FPR."""
    from marlguard.detector.offline.scoring import score_dataset, truth_report
    from marlguard.streams.datasets.dataset import concat_datasets, read_dataset
    from marlguard.tools.lab.evaluation.novelty import label, novelty_table

    ds = concat_datasets([read_dataset(p) for p in paths])
    with progress_bar(len(ds), "score", "step", enabled=progress) as bar:
        scores, flags, attributed, w = score_dataset(ds, ms, bar)
    rows, seq, text = truth_report(ds, w, scores, flags, attributed, ms)
    env = ds.meta["env"]
    for r in rows + seq:
        r["new"] = label(r["attack"], r["setting"], r["rate"], ds.execution)
    points, val_info = operating_points(ms, validation, w, scores, progress) if w.y is not None else ([], None)
    if points:
        from marlguard.tools.lab.evaluation.operating import format_operating

        text += "\n" + format_operating(points)
    reference = reference_rows(team, ds, w, scores, replicates) if team is not None and w.y is not None else []
    if reference:
        from marlguard.tools.lab.evaluation.yardstick import format_yardstick

        text += "\n" + format_yardstick(reference)
    lines = [text] + [f"not run: {attack}/{setting} at {rate:.0%}: {why}" for (attack, setting, rate), why in skipped]
    result = {"model_set": ms.id, "team_id": ms.team_id, "execution": ds.execution, "steps": rows, "sequential": seq,
              "operating_points": points, "validation": val_info, "novelty": novelty_table(env, ds.execution),
              "reference": reference,
              "skipped": [{"attack": c[0], "setting": c[1], "rate": c[2], "why": why} for c, why in skipped]}
    return result, "\n".join(lines)


def operating_points(ms, validation: Path | None, w, scores: dict, progress: bool) -> tuple[list[dict], dict | None]:
    """(operating.py's rows, what the thresholds came from) with thresholds from the clean ``validation``
    dataset; ([], None) without one."""
    from marlguard.detector.offline.scoring import score_dataset
    from marlguard.streams.datasets.dataset import read_dataset
    from marlguard.tools.lab.evaluation.operating import operating_rows, validation_thresholds

    if validation is None:
        return [], None
    val = read_dataset(validation)
    with progress_bar(len(val), "score validation", "step", enabled=progress) as bar:
        val_scores, _, _, vw = score_dataset(val, ms, bar)
    thresholds = validation_thresholds(val_scores)
    info = {"episodes": len(val.episodes), "steps": len(val), "seed_range": "detector_validation",
            "first_seed": min(e.seed for e in val.episodes), "thresholds": thresholds}
    return operating_rows(w, scores, thresholds), info


def reference_rows(team, ds, w, scores: dict, replicates: int) -> list[dict]:
    """The reference table (yardstick.py) of R, raw, own, policy_check and every model of the set."""
    from marlguard.tools.lab.evaluation.yardstick import reference_columns, yardstick

    if team.team_id != ds.meta["team_id"]:
        raise UsageError(f"the test episodes come from team {ds.meta['team_id'][:12]}, the reference holds team "
                         f"{team.team_id[:12]}")
    cols, ref = reference_columns(team, ds, w)
    return yardstick(w, {**cols, **scores}, ref, replicates)


def write(out: Path, env: str, result: dict) -> list[Path]:
    """evaluation.json and evaluation.md (our Table 3 beside the paper's, every metric) into ``out``."""
    from marlguard.tools.lab.evaluation.report import markdown

    out.mkdir(parents=True, exist_ok=True)
    (out / "evaluation.json").write_text(json.dumps(result, indent=1) + "\n")
    (out / "evaluation.md").write_text(markdown(env, result))
    return [out / "evaluation.json", out / "evaluation.md"]
