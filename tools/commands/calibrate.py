"""Rebuilds the shipped closed-loop calibration tables of the thresholded attacks (timed, counterfactual,
stealthy), one JSON per env x attack x setting x compromised agent, and their manifest.

    python -m marlguard.tools.commands.calibrate [--env spread deception] [--attack timed counterfactual stealthy]
                                                [--setting white] [--episodes 5000]
    marlguard calibrate ...                      (the same, as a subcommand)

Each table is computed on the ``attack_calibration`` seed range (generator/attacks/calibrate_loop.py) for the
shipped team of its environment, or --team; black-box tables use the attacker's learned models (--blackbox, default the shipped ones).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shlex
import sys
import time
from pathlib import Path

from marlguard.generator.attacks import ATTACKS

THRESHOLDED = tuple(name for name, cls in ATTACKS.items() if cls.needs_threshold_table)


def add_parser(sub) -> None:
    p = sub.add_parser("calibrate", help="closed-loop rate -> threshold tables of the thresholded attacks",
                       description=__doc__)
    _arguments(p)
    p.set_defaults(func=run)


def _arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--env", nargs="+", default=["spread", "deception"], choices=["spread", "deception"])
    p.add_argument("--attack", nargs="+", default=list(THRESHOLDED), choices=THRESHOLDED)
    p.add_argument("--setting", nargs="+", default=["white"], choices=["white", "black"])
    p.add_argument("--compromised", type=int, default=None, metavar="AGENT",
                   help="compromised agent (default: the paper's, 0 in spread, the first good agent in deception)")
    p.add_argument("--team", metavar="PATH", help="team directory (default: the shipped team of each env)")
    p.add_argument("--blackbox", metavar="DIR", default=None,
                   help="black-box models (marlguard recon) for --setting black (default: the shipped ones)")
    p.add_argument("--episodes", type=int, default=5000, help="episodes per closed-loop run (default 5000)")
    p.add_argument("--out", metavar="DIR", default=None, help="table folder (default: the shipped one)")
    p.add_argument("--quiet", action="store_true")


def load_replica(team, path: str | None, compromised: int | None = None):
    """The attacker's learned models for ``team`` (black-box): the object ``Attack.use_replica`` takes;
    ``path`` None = the shipped models of the team's environment (refused when made for another team)."""
    from marlguard.generator.blackbox import load, load_shipped_blackbox

    if path:
        return load(path, team.team_id, compromised)
    return load_shipped_blackbox(team.env, team.team_id, compromised)


def run(args) -> int:
    from marlguard.generator.attacks import make_attack
    from marlguard.generator.attacks.calibrate_loop import CalibrationConfig, calibrate
    from marlguard.generator.attacks.calibration import TABLE_DIR
    from marlguard.generator.maddpg.team import load_shipped, load_team

    out = Path(args.out) if args.out else TABLE_DIR
    cfg = CalibrationConfig(episodes=args.episodes)
    log = (lambda s: None) if args.quiet else (lambda s: print(s, file=sys.stderr, flush=True))
    for env in args.env:
        try:
            team = load_team(args.team, env=env) if args.team else load_shipped(env)
            replicas = {s: load_replica(team, args.blackbox) for s in args.setting if s == "black"}
        except ValueError as err:
            print(f"marlguard calibrate: error: {err}", file=sys.stderr)
            return 2
        for name in args.attack:
            for setting in args.setting:
                def make(name=name, setting=setting, replicas=replicas):
                    a = make_attack(name, 0.5, setting, args.compromised)
                    return a.use_replica(replicas[setting]) if setting == "black" else a
                t0 = time.perf_counter()
                table = calibrate(team, make, cfg, log)
                table.manifest["command"] = "python -m marlguard.tools.commands.calibrate " + shlex.join(
                    ["--env", env, "--attack", name, "--setting", setting, "--episodes", str(args.episodes)])
                path = table.save(out)
                _record(out, path, table)
                log(f"wrote {path} ({time.perf_counter() - t0:.1f} s)")
    return 0


def _record(folder: Path, path: Path, table) -> None:
    """manifest.json beside the tables: per file its sha256, team id, seeds and command."""
    man_path = folder / "manifest.json"
    manifest = json.loads(man_path.read_text()) if man_path.is_file() else {
        "what": "closed-loop rate -> threshold tables of the thresholded attacks", "tables": {}}
    manifest["tables"][path.name] = {
        "sha256": hashlib.sha256(path.read_bytes()).hexdigest(), "team_id": table.team_id, "env": table.env,
        "attack": table.attack, "setting": table.setting, "compromised": table.compromised,
        "seed_range": table.manifest["seed_range"], "first_seed": table.manifest["first_seed"],
        "episodes": table.manifest["episodes"], "command": table.manifest["command"]}
    man_path.write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m marlguard.tools.commands.calibrate", description=__doc__)
    _arguments(p)
    return run(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
