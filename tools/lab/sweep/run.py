"""The sweep: every registered attack x setting x rate on a team, to sweep.csv, PNG plots and manifest.json.

Every cell runs the same episodes (the ``sweeps`` seed range, episode k = seed start + k) as the clean
team and a random team, so each drop is a paired difference (generator/rollout/effect.py computes them):

    drop %     = (R_clean - R_attack) / |R_clean| x 100,   with the 95 % interval of the paired mean
    normalised = (R_clean - R_attack) / (R_clean - R_random)

A cell the generator refuses is a row with a status instead of figures (tools/lab/sweep/cells.py).
sweep.csv holds no wall times, so the same sweep writes the same bytes; manifest.json holds the command,
seeds, team ids, the wall time of the whole sweep and of each cell (``cell_seconds``), and every file's sha256.
"""

from __future__ import annotations

import logging
import shlex
import time
from dataclasses import dataclass, field
from pathlib import Path

from marlguard.generator.rollout.execution import DEFAULT_EXECUTION, DEFAULT_SECRET
from marlguard.streams.artifacts import sha256_file, write_json
from marlguard.streams.errors import MarlguardError, UsageError
from marlguard.streams.progress import progress_bar

logger = logging.getLogger(__name__)

DEFAULT_RATES = (0.0, 0.25, 0.5, 0.75, 1.0)
QUICK_RATES = (0.0, 0.5, 1.0)
DEFAULT_EPISODES = 1000
QUICK_EPISODES = 100


@dataclass
class SweepConfig:
    """One sweep. ``env`` spread, deception or all (both); ``episodes`` None: 1000 per cell (100 with
    ``quick``); ``attacks`` None: every registered one; ``rates`` None: 0, .25, .5, .75, 1 (0, .5, 1 with
    ``quick``, which also adds no highest-reachable-rate cells); ``team`` a team folder instead of the
    shipped team (one env only); ``blackbox`` / ``adversary`` None: the shipped black-box models / policies;
    ``compromised`` None: each attack's default agent; ``execution`` how every run executes the team's
    policy (soft or sampled; artifacts made for the other mode are refused, so their cells are not run);
    ``secret`` the run secret keying every run's draws and attack streams (None: the documented lab secret;
    never written: the manifest says only which kind applied)."""

    out: str | Path
    env: str = "all"
    episodes: int | None = None
    attacks: tuple[str, ...] | None = None
    settings: tuple[str, ...] = ("white", "black")
    rates: tuple[float, ...] | None = None
    quick: bool = False
    blackbox: str | None = None
    team: str | None = None
    adversary: str | None = None
    compromised: int | None = None
    episode_len: int = 25
    execution: str = DEFAULT_EXECUTION
    secret: int | None = field(default=None, repr=False)

    def envs(self) -> list[str]:
        return ["spread", "deception"] if self.env == "all" else [self.env]

    def cell_episodes(self) -> int:
        return self.episodes if self.episodes is not None else (QUICK_EPISODES if self.quick else DEFAULT_EPISODES)

    def cell_rates(self) -> list[float]:
        return list(self.rates) if self.rates is not None else list(QUICK_RATES if self.quick else DEFAULT_RATES)

    def command(self) -> str:
        """The flags of this sweep spelled out, so the manifest's command reproduces it whatever the defaults."""
        flags = ["--env", self.env, "--episodes", str(self.cell_episodes()), "--settings", ",".join(self.settings),
                 "--out", str(self.out), "--episode-len", str(self.episode_len), "--execution", self.execution]
        given = {"attacks": ",".join(self.attacks) if self.attacks is not None else None,
                 "rates": ",".join(f"{r:g}" for r in self.rates) if self.rates is not None else None,
                 "team": self.team, "blackbox": self.blackbox, "adversary": self.adversary,
                 "compromised": self.compromised}
        for name, value in given.items():
            if value is not None:
                flags += [f"--{name}", str(value)]
        return "marlguard sweep " + shlex.join(flags + (["--quick"] if self.quick else []))


@dataclass
class SweepResult:
    """Every row (as sweep.csv holds them), the per-env effect tables and the Table 1 summary as printed,
    the files written, and the wall time of each cell that ran (keyed as ``csvio.cell_key``)."""

    rows: list[dict]
    tables: list[str]
    summary: str
    files: list[Path]
    cell_seconds: dict[str, float] = field(default_factory=dict)
    seconds: float = 0.0


def check_config(cfg: SweepConfig) -> None:
    """UsageError naming the flag of the first value the sweep cannot use."""
    from marlguard.generator.attacks import ATTACKS
    from marlguard.generator.rollout.execution import check_execution

    check_execution(cfg.execution)
    if cfg.team and len(cfg.envs()) != 1:
        raise UsageError("--team: give the one --env the team plays")
    for a in cfg.attacks or ():
        if a not in ATTACKS or ATTACKS[a].clean:
            known = ", ".join(n for n, cls in ATTACKS.items() if not cls.clean)
            raise UsageError(f"--attacks: unknown attack {a!r}; known: {known}")
        if cfg.execution not in ATTACKS[a].executions:  # before anything is written
            raise UsageError(f"--attacks: attack {a!r} is defined for {', '.join(ATTACKS[a].executions)} execution "
                             f"only, not {cfg.execution}; run it with --execution {ATTACKS[a].executions[0]}")
    for s in cfg.settings:
        if s not in ("white", "black"):
            raise UsageError(f"--settings: unknown setting {s!r}; known: white, black")
    if any(not 0.0 <= r <= 1.0 for r in cfg.cell_rates()):
        raise UsageError(f"--rates: every rate must lie in [0, 1], got {','.join(f'{r:g}' for r in cfg.cell_rates())}")
    if cfg.cell_episodes() < 2:
        raise UsageError(f"--episodes: need at least 2 episodes per cell for an interval, got {cfg.cell_episodes()}")


def run_sweep(cfg: SweepConfig, progress: bool = True) -> SweepResult:
    """Checks every cell, measures the runnable ones env by env (each env a ``progress_bar``; ``progress``
    False: none), writes sweep.csv, the plots and manifest.json."""
    from marlguard.tools.lab.sweep.cells import check_cells
    from marlguard.tools.lab.sweep.csvio import write_csv
    from marlguard.tools.lab.sweep.plots import plot_all
    from marlguard.tools.lab.sweep.report import summary

    check_config(cfg)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    t_all = time.perf_counter()
    rows, tables, teams, seconds = [], [], {}, {}
    for env in cfg.envs():
        try:
            checked = check_cells(env, list(cfg.attacks) if cfg.attacks else None, list(cfg.settings),
                                  cfg.cell_rates(), cfg.blackbox, cfg.compromised, extend_reach=not cfg.quick,
                                  adversary=cfg.adversary, team_dir=cfg.team, execution=cfg.execution)
        except MarlguardError:
            raise
        except ValueError as err:  # no such team, an agent it does not have
            raise UsageError(str(err)) from None
        teams[env] = checked.team.team_id
        env_rows, table, env_seconds = measure(env, checked, cfg, progress)
        rows += env_rows
        tables.append(table)
        seconds.update(env_seconds)
    write_csv(out / "sweep.csv", rows)
    files = [out / "sweep.csv", *plot_all(rows, out)]
    total = time.perf_counter() - t_all
    write_manifest(out, files, cfg, teams, seconds, total)
    return SweepResult(rows, tables, summary(rows), files, seconds, total)


def measure(env: str, checked, cfg: SweepConfig, progress: bool = True) -> tuple[list[dict], str, dict]:
    """(every row of ``checked``, the printed effect table, each measured cell's seconds): runs the runnable
    cells, the clean and random team first."""
    from marlguard.generator.attacks import attack_options
    from marlguard.generator.rollout.effect import METRIC, effect_table, effects
    from marlguard.tools.lab.sweep.csvio import cell_key, measured_row, refused_row

    episodes = cfg.cell_episodes()
    runnable = [c.key for c in checked.cells if c.status == "ok"]
    with progress_bar(len(runnable) + 2, f"sweep {env}", "cell", enabled=progress) as bar:
        done = effects(checked.team, runnable, episodes, episode_len=cfg.episode_len, replica=checked.replica,
                       compromised=cfg.compromised, progress=bar, options=attack_options(cfg.adversary),
                       execution=cfg.execution, secret=DEFAULT_SECRET if cfg.secret is None else cfg.secret)
    table = f"{env}: {episodes} episodes per cell, seeds from the sweeps range\n{effect_table(env, done)}\n"
    measured = {(c.attack, c.setting, c.rate): c for c in done[2:]}
    rows = [measured_row(env, METRIC[env], c, "") for c in done[:2]]
    for c in checked.cells:
        if c.status == "ok":
            rows.append(measured_row(env, METRIC[env], measured[c.key], c.note))
        else:
            rows.append(refused_row(env, METRIC[env], c.key, c.status, c.note))
    seconds = {cell_key(measured_row(env, "", c, "")): round(c.seconds, 3) for c in done}
    return rows, table, seconds


def write_manifest(out: Path, files: list[Path], cfg: SweepConfig, teams: dict[str, str],
                   cell_seconds: dict[str, float], seconds: float) -> None:
    """manifest.json beside the outputs: the command, seeds, team ids, wall times and each file's sha256."""
    from marlguard.streams.seeds import seed_range

    manifest = {"what": "marlguard sweep: attack x setting x rate, paired seeds", "command": cfg.command(),
                "seed_range": "sweeps", "first_seed": seed_range("sweeps").start,
                "episodes_per_cell": cfg.cell_episodes(), "episode_len": cfg.episode_len, "execution": cfg.execution,
                "run_secret": "lab (the documented default)" if cfg.secret is None else "user-held (--secret-file)",
                "team_ids": teams,
                "seconds": round(seconds, 1), "cell_seconds": cell_seconds,
                "files": {f.name: sha256_file(f) for f in files}}
    write_json(out / "manifest.json", manifest, indent=1)
