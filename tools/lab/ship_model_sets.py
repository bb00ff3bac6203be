"""Rebuilds the shipped detector model sets from the shipped teams (a maintainer's command).

    python -m marlguard.tools.lab.ship_model_sets [--env spread deception] [--epochs 2]

For each environment: 8,800 clean training episodes (220,000 steps, the paper's size) and 8,800 randomly-
timed white-box 50 % episodes from the detector_train seed range (the compromised agent each good agent in
turn), 2,000 clean validation episodes from
detector_validation (thresholds at 1 % false positives), then `marlguard fit` of the default set into
detector/model_sets/<env>. The datasets go to a temporary folder: they are regenerated, never committed.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

from marlguard.detector.modelsets.shipped import shipped_model_set_dir
from marlguard.streams.envspec import GOOD, env_spec
from marlguard.streams.seeds import seed_range
from marlguard.tools.lab.procs import marlguard_cmd

SHIPPED_MODELS = "ensemble"


def build(env: str, epochs: int, episodes: int, tmp: Path, out: Path | None = None) -> None:
    val = seed_range("detector_validation").start
    # The attacked half is split over every good agent as the compromised one: a model trained on agent 0
    # alone missed most overrides of agent 2 (spread AUROC 0.73), and an operator cannot know which it is.
    good = [i for i, role in enumerate(env_spec(env).roles) if role == GOOD]
    runs = {"clean": ("none", 0.0, seed_range("detector_train/clean").take(episodes).start, episodes, None),
            "validation": ("none", 0.0, val, max(200, episodes // 4), None)}
    for k, m in enumerate(good):
        runs[f"random50-m{m}"] = ("random", 0.5, seed_range("detector_train/attacked").cell(k, episodes // len(good)).start,
                                  episodes // len(good), m)
    for name, (attack, rate, seed, n, m) in runs.items():
        args = ["generate", "--env", env, "--episodes", str(n), "--attack", attack, "--rate", str(rate), "--seed", str(seed),
                "--run", name, "--out", str(tmp / f"{env}-{name}.parquet")] + (["--compromised", str(m)] if m is not None else [])
        subprocess.run(marlguard_cmd(*args), check=True)
    data = [str(tmp / f"{env}-{name}.parquet") for name in runs if name != "validation"]
    subprocess.run(marlguard_cmd("fit", "--env", env, "--data", *data, "--validation", str(tmp / f"{env}-validation.parquet"),
                                 "--models", SHIPPED_MODELS, "--epochs", str(epochs), "--out", str(out or shipped_model_set_dir(env))),
                   check=True)
    _describe(out or shipped_model_set_dir(env), env, episodes, epochs, good)


def _describe(folder: Path, env: str, episodes: int, epochs: int, good: list[int]) -> None:
    """Records how the set was made (the temporary dataset paths fit wrote mean nothing once deleted)."""
    import json

    path = folder / "manifest.json"
    manifest = json.loads(path.read_text())
    manifest["made_by"] = f"python -m marlguard.tools.lab.ship_model_sets --env {env} --episodes {episodes} --epochs {epochs}"
    manifest["train"] = [f"{episodes} clean episodes, detector_train seeds from {seed_range('detector_train').start}",
                         f"{episodes} random white-box 50 % episodes, compromised agent in turn each of {good} "
                         f"({episodes // len(good)} each), detector_train seeds from {seed_range('detector_train/attacked').start}"]
    manifest["validation"] = f"{max(200, episodes // 4)} clean episodes, detector_validation seeds"
    manifest.pop("created_by", None)
    path.write_text(json.dumps(manifest, indent=1) + "\n")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--env", nargs="+", default=["spread", "deception"])
    p.add_argument("--epochs", type=int, default=2)
    p.add_argument("--episodes", type=int, default=8800)
    p.add_argument("--out", type=Path, default=None, help="write here (one env) instead of the shipped folder")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        for env in args.env:
            build(env, args.epochs, args.episodes, Path(tmp), args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
