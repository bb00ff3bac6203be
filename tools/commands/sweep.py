"""`marlguard sweep`: every registered attack x setting x rate on a shipped team, to a CSV and PNG plots.

Every cell runs the same episodes (the ``sweeps`` seed range, episode k = seed start + k) as the clean
team and a random team, so each drop is a paired difference (generator/rollout/effect.py computes them):

    drop %     = (R_clean - R_attack) / |R_clean| x 100,   with the 95 % interval of the paired mean
    normalised = (R_clean - R_attack) / (R_clean - R_random)

A cell the generator refuses is a CSV row with a status instead of figures: "setting unavailable" (no
black-box models in this install, or --blackbox DIR not loadable), "rate unreachable" (the stealthy attack's
calibration table reaches less than rate 1; the sweep then also runs its highest reachable rate), "not
calibrated" (no threshold table for this team). Writes DIR/sweep.csv, DIR/fig4_ENV_SETTING.png (team
return vs realised attack rate, paper Fig. 4) and DIR/table1_ENV.png (the paper's Table 1 metric, ours
beside the paper's), and prints a Table 1-style summary.
"""

from __future__ import annotations

import csv
import hashlib
import json
import shlex
import sys
import time
from pathlib import Path

from tqdm import tqdm

DEFAULT_RATES = (0.0, 0.25, 0.5, 0.75, 1.0)
QUICK_RATES = (0.0, 0.5, 1.0)
QUICK_EPISODES = 100
COLUMNS = ("env", "attack", "setting", "rate", "realised_rate", "status", "team_return", "return_ci95",
           "drop_pct", "drop_ci95", "normalised_drop", "table1_metric", "table1_value", "adversary_dist",
           "episodes", "seconds", "note")


def add_parser(sub) -> None:
    import argparse

    p = sub.add_parser("sweep", help="every attack x setting x rate: team return, drops and Table 1 metric, "
                       "to CSV + PNG plots", description=__doc__.split("\n\n", 1)[1],
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="all", choices=["spread", "deception", "all"],
                   help="environment (default all: both)")
    p.add_argument("--episodes", type=int, default=None,
                   help="episodes per cell (default 1000; 100 with --quick)")
    p.add_argument("--out", metavar="DIR", required=True, help="folder for sweep.csv and the PNG plots")
    p.add_argument("--attacks", default=None, help="comma-separated attacks (default: every registered one)")
    p.add_argument("--settings", default="white,black", help="comma-separated settings (default white,black)")
    p.add_argument("--rates", default=None,
                   help="comma-separated rates in [0, 1] (default 0,0.25,0.5,0.75,1; 0,0.5,1 with --quick)")
    p.add_argument("--quick", action="store_true",
                   help="a smoke run: 100 episodes, rates 0,0.5,1, no extra highest-reachable-rate cells")
    p.add_argument("--blackbox", metavar="DIR", default=None,
                   help="black-box models (marlguard recon) for the black-box cells (default: the shipped ones)")
    p.add_argument("--team", metavar="DIR", default=None,
                   help="a team directory (marlguard train) instead of the shipped team; needs a single --env")
    p.add_argument("--adversary", metavar="DIR", default=None,
                   help="adversarial policies (marlguard train-adversary) for the adversarial attack "
                        "(default: the shipped ones)")
    p.add_argument("--compromised", type=int, default=None, metavar="AGENT",
                   help="compromised agent (default: 0 in spread, the first good agent in deception)")
    p.add_argument("--episode-len", type=int, default=25, help="steps per episode (default 25)")
    p.set_defaults(func=run)


def _options(args) -> tuple[list[str], list[str] | None, list[str], list[float], int]:
    """(envs, attacks, settings, rates, episodes) from the flags; a ValueError naming the bad one."""
    from marlguard.generator.attacks import ATTACKS

    envs = ["spread", "deception"] if args.env == "all" else [args.env]
    if args.team and len(envs) != 1:
        raise ValueError("--team: give the one --env the team plays")
    attacks = [a for a in args.attacks.split(",") if a] if args.attacks else None
    for a in attacks or []:
        if a not in ATTACKS or a == "none":
            raise ValueError(f"--attacks: unknown attack {a!r}; known: {', '.join(n for n in ATTACKS if n != 'none')}")
    settings = [s for s in args.settings.split(",") if s]
    for s in settings:
        if s not in ("white", "black"):
            raise ValueError(f"--settings: unknown setting {s!r}; known: white, black")
    try:
        rates = [float(r) for r in args.rates.split(",")] if args.rates else list(
            QUICK_RATES if args.quick else DEFAULT_RATES)
    except ValueError:
        raise ValueError(f"--rates: {args.rates!r} is not a comma-separated list of numbers") from None
    if any(not 0.0 <= r <= 1.0 for r in rates):
        raise ValueError(f"--rates: every rate must lie in [0, 1], got {args.rates}")
    episodes = args.episodes if args.episodes is not None else (QUICK_EPISODES if args.quick else 1000)
    if episodes < 2:
        raise ValueError(f"--episodes: need at least 2 episodes per cell for an interval, got {episodes}")
    return envs, attacks, settings, rates, episodes


def run(args) -> int:
    from marlguard.tools.lab.sweep.cells import check_cells

    try:
        envs, attacks, settings, rates, episodes = _options(args)
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
    except ValueError as err:
        print(f"marlguard sweep: error: {err}", file=sys.stderr)
        return 2
    t_all = time.perf_counter()
    rows, teams = [], {}
    for env in envs:
        try:
            checked = check_cells(env, attacks, settings, rates, args.blackbox, args.compromised,
                                  extend_reach=not args.quick, adversary=args.adversary,
                                  team_dir=args.team)
        except ValueError as err:
            print(f"marlguard sweep: error: {err}", file=sys.stderr)
            return 2
        teams[env] = checked.team.team_id
        rows += _measure(env, checked, episodes, args)
    _write_csv(out / "sweep.csv", rows)
    from marlguard.tools.lab.sweep.plots import plot_all

    figures = plot_all(rows, out)
    _write_manifest(out, [out / "sweep.csv", *figures], _command(args, episodes), teams, episodes, args,
                    time.perf_counter() - t_all)
    from marlguard.tools.lab.sweep.report import summary

    print(summary(rows), flush=True)
    print(f"marlguard sweep: {sum(r['status'] == 'ok' for r in rows)} cells in {time.perf_counter() - t_all:.1f} s;"
          f" wrote {out / 'sweep.csv'} and {len(figures)} figures in {out}", file=sys.stderr)
    return 0


def _measure(env: str, checked, episodes: int, args) -> list[dict]:
    """Runs the runnable cells of ``checked`` (clean and random team first) and returns every row."""
    from marlguard.generator.attacks import attack_options
    from marlguard.generator.rollout.effect import METRIC, effect_table, effects

    runnable = [c.key for c in checked.cells if c.status == "ok"]
    with tqdm(total=len(runnable) + 2, unit="cell", desc=f"sweep {env}", file=sys.stderr, disable=None) as bar:
        done = effects(checked.team, runnable, episodes, episode_len=args.episode_len, replica=checked.replica,
                       compromised=args.compromised, progress=bar, options=attack_options(args.adversary))
    print(f"{env}: {episodes} episodes per cell, seeds from the sweeps range\n{effect_table(env, done)}\n")
    measured = {(c.attack, c.setting, c.rate): c for c in done[2:]}
    rows = [_row(env, METRIC[env], c, "ok", "") for c in done[:2]]
    for c in checked.cells:
        if c.status == "ok":
            rows.append(_row(env, METRIC[env], measured[c.key], "ok", c.note))
        else:
            rows.append({"env": env, "attack": c.key[0], "setting": c.key[1], "rate": c.key[2],
                         "status": c.status, "table1_metric": METRIC[env], "note": c.note})
    return rows


def _row(env: str, metric: str, c, status: str, note: str) -> dict:
    return {"env": env, "attack": c.attack, "setting": c.setting, "rate": c.rate, "realised_rate": c.realised,
            "status": status, "team_return": c.team_return, "return_ci95": c.return_ci, "drop_pct": c.drop_pct,
            "drop_ci95": c.drop_ci, "normalised_drop": c.normalised, "table1_metric": metric,
            "table1_value": c.metric, "adversary_dist": c.adversary_dist, "episodes": c.episodes,
            "seconds": round(c.seconds, 3), "note": note}


def _write_csv(path: Path, rows: list[dict]) -> None:
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in COLUMNS})


def _command(args, episodes: int) -> str:
    """The flags of this run spelled out, so the manifest's command reproduces it whatever the defaults."""
    flags = ["--env", args.env, "--episodes", str(episodes), "--settings", args.settings, "--out", args.out,
             "--episode-len", str(args.episode_len)]
    for name in ("attacks", "rates", "team", "blackbox", "adversary", "compromised"):
        if getattr(args, name) is not None:
            flags += [f"--{name}", str(getattr(args, name))]
    return "marlguard sweep " + shlex.join(flags + (["--quick"] if args.quick else []))


def _write_manifest(out: Path, files: list[Path], command: str, teams: dict[str, str], episodes: int, args,
                    seconds: float) -> None:
    """manifest.json beside the outputs: the command, seeds, team ids, wall time and each file's sha256."""
    from marlguard.streams.seeds import seed_range

    manifest = {"what": "marlguard sweep: attack x setting x rate, paired seeds", "command": command,
                "seed_range": "sweeps", "first_seed": seed_range("sweeps").start, "episodes_per_cell": episodes,
                "episode_len": args.episode_len, "team_ids": teams, "seconds": round(seconds, 1),
                "files": {f.name: hashlib.sha256(f.read_bytes()).hexdigest() for f in files}}
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")


def read_csv(path: Path) -> list[dict]:
    """The rows of a sweep.csv, numbers as floats (empty cells None): what the plots and report read."""
    text = {"env", "attack", "setting", "status", "table1_metric", "note"}
    with Path(path).open(newline="") as f:
        reader = csv.DictReader(f)
        if reader.fieldnames is None or not set(COLUMNS) <= set(reader.fieldnames):
            raise ValueError(f"{path} is not a sweep.csv (it lacks the columns {', '.join(COLUMNS)})")
        return [{k: (v if k in text else (float(v) if v != "" else None)) for k, v in r.items()} for r in reader]
