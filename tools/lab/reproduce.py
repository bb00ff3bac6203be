"""Every table and figure of the results documents, regenerated in-process through the lab:

    teams/                          the shipped teams' clean metrics (README's table; tools/lab/teams.py),
                                    compared with those their manifests recorded
    generator/results/              the sweep of generator/RESULTS.md: sweep.csv, Fig. 4 and Table 1 plots
    generator/planned50/            its Table 2 at T = 50 (the planned attack, rates 0 and 1)
    detector/results/ENV/           detector/RESULTS.md's evaluation of the shipped model set of ENV
    detector/results/ENV/adversarial/   and of the adversarial policy, which came later (its own seeds)

with the same commands, seeds and episode counts as the documents' "Regenerate" sections, so a full run
writes the shipped sweep.csv and evaluation.json byte for byte (each is compared with the shipped copy);
``quick`` runs every part on a few episodes and rates, as a smoke test. The expected time is estimated from
the episode counts, at per-episode costs measured on the shared 2-core machine (SECONDS_PER_EPISODE): it is
an estimate, not a promise. Trained artifacts (teams, black-box models, adversarial policies, model sets,
calibration tables) are used as shipped, never retrained. ``execution`` sampled runs every part under
sampled execution: the sweep is compared with its shipped sampled copy (generator/results/sampled), the other
results are soft and are not compared, and cells whose artifacts exist only for soft execution are reported as
not run.
"""

from __future__ import annotations

import filecmp
import json
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from marlguard.generator.rollout.execution import DEFAULT_EXECUTION

logger = logging.getLogger(__name__)

DEFAULT_OUT = Path("out") / "reproduce"
# Wall seconds per 25-step episode (the full sweep's per-cell times): plain overrides, black-box overrides
# (the replica runs every step), and attacks that plan over candidates (4 candidates on world copies,
# or through the replica and the transition model in black-box).
SECONDS_PER_EPISODE = {"plain": 0.00013, "black": 0.00035, "planning white": 0.001, "planning black": 0.0065}
SCORE_SECONDS_PER_EPISODE = 0.0006  # writing the test set and scoring it with the shipped model set
PART_OVERHEAD_S = 3.0  # imports, loading the team, models, plots


@dataclass
class ReproduceConfig:
    """``out``: the folder everything goes to (default out/reproduce under the working directory);
    ``quick``: every part on a few episodes (for a test); ``execution``: how every part executes the teams."""

    out: str | Path = DEFAULT_OUT
    quick: bool = False
    execution: str = DEFAULT_EXECUTION


@dataclass
class Part:
    """One regenerated result: where it goes, what it runs (``cells``: (attack, setting, rate, episodes,
    episode_len, scored) for the estimate), where its shipped copy is, and how to make it."""

    name: str
    folder: Path
    cells: list[tuple[str, str, float, int, int, bool]]
    make: Callable[[bool], object]  # called with whether to report progress
    shipped: Path | None = None
    compare: Callable[[], dict[str, bool]] | None = None  # another check against what was shipped

    def episodes(self) -> int:
        return sum(c[3] for c in self.cells)

    def expected_s(self) -> float:
        return PART_OVERHEAD_S + sum(_cost(a, s, r) * n * t_len / 25 + (SCORE_SECONDS_PER_EPISODE * n if scored else 0)
                                     for a, s, r, n, t_len, scored in self.cells)


@dataclass
class Reproduction:
    """Per part: its folder, the files written, wall and expected seconds, and which files equal the
    shipped copy (full runs only)."""

    parts: list[dict] = field(default_factory=list)
    seconds: float = 0.0


def _cost(attack: str, setting: str, rate: float) -> float:
    if rate == 0.0 or attack in ("none", "random-team"):
        return SECONDS_PER_EPISODE["plain"]
    if attack in ("counterfactual", "stealthy"):
        return SECONDS_PER_EPISODE[f"planning {setting}"]
    return SECONDS_PER_EPISODE["black" if setting == "black" else "plain"]


def parts(cfg: ReproduceConfig) -> list[Part]:
    """Every part of the reproduction, in the order it runs."""
    from marlguard.tools.lab.teams import write_team_metrics

    out, quick, execution = Path(cfg.out), cfg.quick, cfg.execution
    n_team = 50 if quick else 1000
    found = [Part("teams' clean metrics", out / "teams", [("none", "white", 0.0, 2 * n_team, 25, False)],
                  lambda progress: write_team_metrics(("spread", "deception"), n_team, out / "teams", execution),
                  compare=lambda: {f"{env} metrics": t["equal"] for env, t in
                                   json.loads((out / "teams" / "teams.json").read_text()).items()})]
    found += _sweep_parts(out, quick, execution)
    for env in ("spread", "deception"):
        found += _evaluation_parts(out, env, quick, execution)
    return found


def _sweep_parts(out: Path, quick: bool, execution: str = DEFAULT_EXECUTION) -> list[Part]:
    from marlguard.tools.lab.sweep.run import SweepConfig, run_sweep

    n = 20 if quick else 1000
    sweep = SweepConfig(out=out / "generator" / "results", env="all", episodes=n, quick=quick, execution=execution)
    planned = SweepConfig(out=out / "generator" / "planned50", env="deception", attacks=("planned",),
                          settings=("white",), rates=(0.0, 1.0), episode_len=50, episodes=n, execution=execution)
    return [Part("the sweep (generator/RESULTS.md)", Path(sweep.out), _sweep_cells(sweep), lambda progress: run_sweep(sweep, progress),
                 _shipped("generator", "results", *(("sampled",) if execution == "sampled" else ()))),
            Part("Table 2 at T = 50", Path(planned.out), _sweep_cells(planned),
                 lambda progress: run_sweep(planned, progress))]


def _sweep_cells(cfg) -> list[tuple]:
    from marlguard.tools.lab.evaluation.protocol import plan

    cells = []
    for env in cfg.envs():
        keys = [("none", "none", 0.0), ("random-team", "none", 0.0)]
        keys += plan(env, list(cfg.attacks) if cfg.attacks else None, list(cfg.settings), cfg.cell_rates(), cfg.execution)
        cells += [(a, s, r, cfg.cell_episodes(), cfg.episode_len, False) for a, s, r in keys]
    return cells


def _evaluation_parts(out: Path, env: str, quick: bool, execution: str = DEFAULT_EXECUTION) -> list[Part]:
    from marlguard.generator.attacks import ATTACKS
    from marlguard.tools.lab.evaluation.protocol import DEFAULT_RATES, EvaluationConfig, evaluate, plan

    n, rates = (10, (0.5,)) if quick else (400, DEFAULT_RATES)
    fitted_on = shipped_set_execution(env, execution)
    if fitted_on != execution:
        logger.info("detector evaluation of %s not run: no shipped model set fitted on %s execution (%s)", env,
                    execution, fitted_on or "none shipped")
        return []
    folder = out / "detector" / "results" / env
    # The adversarial policy came after the shipped evaluation: it has its own run, as in detector/RESULTS.md.
    first = tuple(a for a in ATTACKS if a not in ("none", "adversarial") and execution in ATTACKS[a].executions
                  and not ATTACKS[a].by_name_only)
    found = []
    for attacks, where, shipped in ((first, folder, _shipped("detector", "results", env)),
                                    (("adversarial",), folder / "adversarial",
                                     _shipped("detector", "results", env, "adversarial"))):
        ev = EvaluationConfig(env=env, episodes=n, attacks=attacks, rates=rates, out=where, execution=execution,
                              validation_episodes=40 if quick else EvaluationConfig.validation_episodes)
        cells = [(a, s, r, n, 25, True) for a, s, r in [("none", "white", 0.0), *plan(env, list(attacks),
                                                                                       list(ev.settings), list(rates),
                                                                                       execution)]]
        name = f"detector evaluation, {env}" + (" (adversarial)" if attacks == ("adversarial",) else "")
        found.append(Part(name, where, cells, lambda progress, ev=ev: evaluate(ev, progress), shipped))
    return found


def shipped_set_execution(env: str, execution: str) -> str | None:
    """The execution mode the shipped model set of ``env`` for ``execution`` was fitted on (its manifest; none
    recorded: soft); None when no such set is shipped."""
    import json

    from marlguard.detector.modelsets.model_set import fitted_execution
    from marlguard.detector.modelsets.shipped import shipped_model_set_dir

    manifest = Path(shipped_model_set_dir(env, execution)) / "manifest.json"
    return fitted_execution(json.loads(manifest.read_text())) if manifest.is_file() else None


def _shipped(package: str, *parts: str) -> Path | None:
    """The shipped copy of a results folder (absent in an install without the results)."""
    import importlib

    folder = Path(importlib.import_module(f"marlguard.{package}").__file__).parent.joinpath(*parts)
    return folder if folder.is_dir() else None


def expected(cfg: ReproduceConfig) -> str:
    """What the run will take, said before it starts."""
    todo = parts(cfg)
    seconds = sum(p.expected_s() for p in todo)
    return (f"reproducing {len(todo)} results into {cfg.out}{' (quick)' if cfg.quick else ''}: expected about "
            f"{_duration(seconds)} (estimated from the episode counts, {sum(p.episodes() for p in todo):,} "
            f"episodes, at per-episode costs measured on a 2-core machine)")


def _duration(seconds: float) -> str:
    return f"{seconds:.0f} s" if seconds < 120 else f"{seconds / 60:.0f} min"


def reproduce(cfg: ReproduceConfig, progress: bool = True) -> Reproduction:
    """Runs every part; writes OUT/reproduce.json (per part: files, seconds, expected seconds, and in a full
    run which files equal the shipped copy)."""
    done, t0 = Reproduction(), time.perf_counter()
    for part in parts(cfg):
        logger.info("%s -> %s", part.name, part.folder)
        t_part = time.perf_counter()
        part.make(progress)
        entry = {"name": part.name, "folder": str(part.folder), "episodes": part.episodes(),
                 "seconds": round(time.perf_counter() - t_part, 1), "expected_s": round(part.expected_s(), 1),
                 "files": sorted(str(p.relative_to(part.folder)) for p in part.folder.iterdir() if p.is_file())}
        # The shipped results are soft, and the sweep also sampled (generator/results/sampled): what exists is
        # compared; a part with no shipped copy of this mode has no shipped figure to equal.
        comparable = cfg.execution == "soft" or part.shipped is not None and part.shipped.name == cfg.execution
        if not cfg.quick and comparable and (part.shipped is not None or part.compare is not None):
            entry["same_as_shipped"] = part.compare() if part.compare else _compare(part.folder, part.shipped)
        done.parts.append(entry)
    done.seconds = round(time.perf_counter() - t0, 1)
    out = Path(cfg.out)
    (out / "reproduce.json").write_text(json.dumps({"quick": cfg.quick, "execution": cfg.execution,
                                                    "seconds": done.seconds, "parts": done.parts}, indent=1) + "\n")
    return done


def _compare(folder: Path, shipped: Path) -> dict[str, bool]:
    """For the tables (CSV, JSON, markdown; not the PNGs, which depend on the matplotlib version) that have a
    shipped copy: whether the new file is byte-identical to it."""
    return {p.name: filecmp.cmp(p, shipped / p.name, shallow=False) for p in sorted(folder.iterdir())
            if p.suffix in (".csv", ".json", ".md") and p.name != "manifest.json" and (shipped / p.name).is_file()}
