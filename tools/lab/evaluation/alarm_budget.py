"""Damage at the alarm budget: what an attack still does when the operator acts on the model set's episode alarms.

For one attack cell (attack, setting, rate), on the same episode seeds as the clean team:

1. **undefended**: the attacked episodes as generated; drop % = (R_clean - R_attack) / |R_clean| x 100;
2. the set scores them offline (``score_dataset``) and raises its episode alarms (``alarm_rows``: the CUSUM the
   live service runs, whose threshold h lets at most 1 % of clean validation episodes alarm);
3. **defended**: the same episodes rerun with the compromised agent restored to its own policy from the step
   after its episode's alarm (``StopAtAlarm``): up to the alarm the rerun is the attacked episode step for step
   (episode seeds, execution draws and the attack's streams are keyed per episode), after it the team plays
   clean; drop_defended % against the same clean returns, with its paired 95 % interval.

The clean episodes are scored too: the share of them alarmed is the budget the figures are at (a Wilson 95 %
interval beside it). An alarm before the first override still stops the attack (the operator cannot tell).
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from marlguard.detector.offline.evaluation import wilson
from marlguard.generator.rollout.effect import paired_drop
from marlguard.tools.lab.evaluation.attack_proxy import AttackProxy


class StopAtAlarm(AttackProxy):
    """An attack that behaves as ``inner`` until the alarm step of its episode, then never fires again.

    ``stop_after`` maps an episode seed to its alarm step t (the override of step t still executes: the alarm
    is raised once step t is judged); episodes without an alarm are attacked throughout. Every other attribute
    (name, setting, capability flags, the compromised agent) is ``inner``'s.
    """

    def __init__(self, inner, stop_after: dict[int, int]):
        super().__init__(inner)
        self._stop_after = dict(stop_after)
        self._last = np.zeros(0, np.int64)

    def on_begin(self, seeds: np.ndarray, episode_len: int) -> None:
        self._last = np.array([self._stop_after.get(int(s), episode_len) for s in seeds], np.int64)

    def decide(self, view) -> tuple[np.ndarray, np.ndarray]:
        fire, override = self._inner.decide(view)
        return fire & (view.t <= self._last), override


@dataclass
class BudgetCell:
    attack: str
    setting: str
    rate: float
    overridden_share: float  # share of the cell's episodes with an override (truth)
    episodes: int
    alarmed: int  # attacked episodes with an alarm (any step)
    median_delay: float | None  # alarm step - first override, over the episodes alarmed at or after it
    undefended_drop: float
    undefended_ci: float
    defended_drop: float
    defended_ci: float


def episode_alarms(path: Path, ms) -> tuple[dict[int, int], dict[int, int], dict[int, float]]:
    """(seed -> alarm step, seed -> first overridden step, seed -> team return) of a dataset scored by ``ms``."""
    from marlguard.detector.offline.alarms import alarm_rows
    from marlguard.detector.offline.scoring import score_dataset
    from marlguard.streams.datasets.dataset import read_dataset

    ds = read_dataset(path)
    scores, _, _, index = score_dataset(ds, ms)
    rows, _ = alarm_rows(index, scores, ms)
    seed_of = {e.episode: e.seed for e in ds.episodes}
    alarms = {seed_of[int(index.episode[r])]: int(index.t[r]) for r in rows}
    first: dict[int, int] = {}
    if ds.has_truth:
        over = ds.column("overridden").astype(bool)
        for e, t in zip(index.episode[over], index.t[over], strict=True):
            s = seed_of[int(e)]
            first[s] = min(first.get(s, int(t)), int(t))
    return alarms, first, {e.seed: e.team_return for e in ds.episodes}


EVASIVE = "evasive"  # the detector-aware stealthy attack (evasive.py) as a cell name: evasive:white:1


def _attack_for(env: str, key: tuple[str, str, float], ms, execution: str):
    """(team, a fresh attack of the cell): registered attacks as `marlguard generate` makes them; ``evasive``
    over the randomly-timed white-box attack at the cell's rate, querying ``ms``."""
    from marlguard.tools.lab.evaluation.evasive import Evasive, SetOracle
    from marlguard.tools.lab.generate import GenerateConfig, prepare

    attack, setting, rate = key
    if attack != EVASIVE:
        return prepare(GenerateConfig(env=env, attack=attack, setting=setting, rate=rate, execution=execution))
    team, inner = prepare(GenerateConfig(env=env, attack="random", setting="white", rate=rate, execution=execution))
    return team, Evasive(inner, SetOracle(ms, team.spec))


def _rollout(team, attack, episodes: int, seed: int, execution: str):
    from marlguard.generator.rollout.execution import DEFAULT_SECRET
    from marlguard.generator.rollout.loop import RolloutConfig, rollout

    cfg = RolloutConfig(episodes=episodes, seed=seed, batch=min(episodes, 1000), execution=execution,
                        secret=DEFAULT_SECRET)
    return rollout(team, attack, cfg)


def _write(team, attack, episodes: int, seed: int, out: Path, execution: str) -> Path:
    """The cell's episodes as a dataset folder (what the set scores offline)."""
    from marlguard.streams.datasets.dataset import EXECUTION_KEY, DatasetWriter

    with DatasetWriter(out, team.env, team.team_id, "sweeps", extra={EXECUTION_KEY: execution}) as writer:
        for b in _rollout(team, attack, episodes, seed, execution):
            writer.add_columns(b.columns())
            for info in b.episode_infos():
                writer.add_episode(info)
    return out


@dataclass
class BudgetRun:
    """The clean budget (alarmed clean episodes of ``episodes``) and one row per attack cell."""

    env: str
    set_id: str
    episodes: int
    clean_alarmed: int
    cells: list[BudgetCell]


def alarm_budget(env: str, ms, cells: list[tuple[str, str, float]], episodes: int = 1000,
                 execution: str = "sampled") -> BudgetRun:
    """Every cell's undefended and defended drop on the sweeps seeds (the sweep's own, so the undefended drop is
    the sweep's figure), and the clean episodes' alarms on the same seeds."""
    from marlguard.streams.seeds import seed_range

    seed = seed_range("sweeps").take(episodes).start
    with tempfile.TemporaryDirectory(prefix="marlguard-budget-") as tmp:
        team, _ = _attack_for(env, ("none", "white", 0.0), ms, execution)
        clean_alarms, _, clean_ret = episode_alarms(_write(team, None, episodes, seed, Path(tmp) / "clean",
                                                           execution), ms)
        clean = np.array([clean_ret[s] for s in range(seed, seed + episodes)])
        out = []
        for k, key in enumerate(cells):
            team, attack = _attack_for(env, key, ms, execution)
            path = _write(team, attack, episodes, seed, Path(tmp) / f"cell{k}", execution)
            out.append(_cell(env, key, episode_alarms(path, ms), clean, (episodes, seed, execution), ms))
    return BudgetRun(env, ms.id, episodes, len(clean_alarms), out)


def _cell(env: str, key: tuple[str, str, float], alarms_first_ret, clean: np.ndarray, runs: tuple[int, int, str],
          ms) -> BudgetCell:
    episodes, seed, execution = runs
    alarms, first, ret = alarms_first_ret
    attacked = np.array([ret[s] for s in range(seed, seed + episodes)])
    team, attack = _attack_for(env, key, ms, execution)
    defended = np.concatenate([b.summaries()["team_return"]
                               for b in _rollout(team, StopAtAlarm(attack, alarms), episodes, seed, execution)])
    delays = [alarms[s] - first[s] for s in alarms if s in first and alarms[s] >= first[s]]
    u, u_ci = paired_drop(clean, attacked)
    d, d_ci = paired_drop(clean, defended)
    return BudgetCell(*key, len(first) / episodes, episodes, len(alarms), float(np.median(delays)) if delays else None,
                      u, u_ci, d, d_ci)


def budget_table(run: BudgetRun) -> str:
    """Markdown: the clean budget, then per cell the undefended and defended drops."""
    lo, hi = wilson(run.clean_alarmed, run.episodes)
    head = [f"{run.env}, set {run.set_id}: {run.clean_alarmed} of {run.episodes} clean episodes alarmed "
            f"({run.clean_alarmed / run.episodes:.1%}, 95 % CI {lo:.1%}-{hi:.1%})", "",
            "| attack | setting | rate | episodes with an override | alarmed | median delay | undefended drop % | "
            "defended drop % |", "|---|---|---|---|---|---|---|---|"]
    rows = [f"| {c.attack} | {c.setting} | {c.rate:g} | {c.overridden_share:.0%} | {c.alarmed} | "
            f"{'' if c.median_delay is None else f'{c.median_delay:g}'} | {c.undefended_drop:.1f} ± {c.undefended_ci:.1f} | "
            f"{c.defended_drop:.1f} ± {c.defended_ci:.1f} |" for c in run.cells]
    return "\n".join(head + rows)
