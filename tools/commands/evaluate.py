"""`marlguard evaluate`: a model set tested on every attack x setting x rate, beside the paper's Table 3.

The protocol of the detectors issue: the supervised models saw clean + randomly-timed white-box 50 %
episodes only, so every other cell measures generalisation. Each cell gets its own test episodes from the
detector_test seed range (disjoint from training and validation), plus one clean test set whose false-
positive rate every cell reports; thresholds are the model set's (calibrated on clean validation data).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

from tqdm import tqdm

from marlguard.tools.lab.procs import marlguard_cmd

DEFAULT_RATES = (0.25, 0.5, 0.75, 1.0)


def add_parser(sub) -> None:
    p = sub.add_parser("evaluate", help="test a model set on every attack x setting x rate (the paper's Table 3)",
                       description=__doc__.split("\n\n")[1].replace("\n", " "))
    p.add_argument("--env", default="spread", choices=["spread", "deception"])
    p.add_argument("--models", metavar="DIR", help="model set folder (default: the shipped set of --env)")
    p.add_argument("--episodes", type=int, default=400, help="test episodes per cell (default 400)")
    p.add_argument("--attacks", default=None, help="comma-separated (default: every registered attack)")
    p.add_argument("--settings", default="white,black", help="comma-separated (default white,black)")
    p.add_argument("--rates", default=",".join(str(r) for r in DEFAULT_RATES), help="comma-separated rates")
    p.add_argument("--out", metavar="DIR", help="write evaluation.json and evaluation.md here")
    p.add_argument("--keep-data", metavar="DIR", help="keep the generated test datasets here")
    p.set_defaults(func=run)


def plan(env: str, attacks: list[str] | None, settings: list[str], rates: list[float]) -> list[tuple[str, str, float]]:
    from marlguard.generator.attacks import ATTACKS

    cells = []
    for name, cls in ATTACKS.items():
        if name == "none" or (attacks and name not in attacks) or env not in cls.envs:
            continue
        cells += [(name, s, r) for s in settings if s in cls.settings for r in rates]
    return cells


def generate(env: str, cell: tuple[str, str, float] | None, episodes: int, seed: int, folder: Path) -> tuple[Path | None, str]:
    """(the dataset, "") or (None, why the generator refused the cell)."""
    attack, setting, rate = cell or ("none", "white", 0.0)
    path = folder / f"{env}-{attack}-{setting}-{rate:g}.parquet"
    args = ["generate", "--env", env, "--attack", attack, "--setting", setting, "--rate", str(rate), "--episodes",
            str(episodes), "--seed", str(seed), "--run", f"{attack}-{setting}-{int(round(rate * 100))}", "--out", str(path)]
    done = subprocess.run(marlguard_cmd(*args), capture_output=True, text=True)
    if done.returncode != 0:
        return None, (done.stderr.strip().splitlines() or ["failed"])[-1].removeprefix("marlguard generate: error: ")
    return path, ""


def run(args) -> int:
    import torch

    from marlguard.detector.modelsets.model_set import load_model_set
    from marlguard.detector.modelsets.shipped import shipped_model_set_dir
    from marlguard.streams.seeds import seed_range

    torch.set_num_threads(1)
    ms = load_model_set(args.models or shipped_model_set_dir(args.env))
    rates = [float(r) for r in args.rates.split(",")]
    cells = plan(args.env, args.attacks.split(",") if args.attacks else None, args.settings.split(","), rates)
    clean_seed = seed_range("detector_test/clean").take(args.episodes).start  # checked before any work
    cell_seeds = [seed_range("detector_test/cells").cell(k, args.episodes).start for k in range(len(cells))]
    with tempfile.TemporaryDirectory(prefix="marlguard-evaluate-") as tmp:
        folder = Path(args.keep_data or tmp)
        folder.mkdir(parents=True, exist_ok=True)
        clean, why = generate(args.env, None, args.episodes, clean_seed, folder)
        if clean is None:
            print(f"marlguard evaluate: error: the clean test episodes could not be generated: {why}", file=sys.stderr)
            return 2
        datasets, skipped = [clean], []
        for k, cell in enumerate(tqdm(cells, desc="generate test cells", file=sys.stderr, disable=None)):
            path, why = generate(args.env, cell, args.episodes, cell_seeds[k], folder)
            (datasets.append(path) if path else skipped.append((cell, why)))
        result = score_and_report(ms, datasets, skipped)
    if args.out:
        write(Path(args.out), args.env, result)
    return 0


def score_and_report(ms, paths: list[Path], skipped: list) -> dict:
    from marlguard.detector.offline.scoring import score_dataset, truth_report
    from marlguard.streams.datasets.dataset import concat_datasets, read_dataset

    ds = concat_datasets([read_dataset(p) for p in paths])
    with tqdm(total=len(ds), unit="step", desc="score", file=sys.stderr, disable=None) as bar:
        scores, flags, attributed, w = score_dataset(ds, ms, bar)
    rows, seq, text = truth_report(ds, w, scores, flags, attributed, ms)
    print(text)
    for (attack, setting, rate), why in skipped:
        print(f"not run: {attack}/{setting} at {rate:.0%}: {why}")
    return {"model_set": ms.id, "team_id": ms.team_id, "steps": rows, "sequential": seq,
            "skipped": [{"attack": c[0], "setting": c[1], "rate": c[2], "why": why} for c, why in skipped]}


def write(out: Path, env: str, result: dict) -> None:
    from marlguard.tools.lab.evaluation.report import markdown

    out.mkdir(parents=True, exist_ok=True)
    (out / "evaluation.json").write_text(json.dumps(result, indent=1) + "\n")
    (out / "evaluation.md").write_text(markdown(env, result))
    print(f"marlguard evaluate: wrote {out / 'evaluation.json'} and {out / 'evaluation.md'}", file=sys.stderr)
