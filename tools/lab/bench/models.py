"""Detector model benchmark: microseconds per step for every registered model, offline scoring rows/s of the
shipped set, and milliseconds per Rerun recording.

Per-model speed does not depend on how long a model trained, so each model is fitted here on a small set
(clean + randomly-timed 50 % episodes of the shipped team, one epoch) and timed on windows of a clean
dataset in two batch sizes: a live micro-batch (128 windows) and offline chunks (4,096); and steps/s over
one pass of 220,000 windows (the clean windows repeated; 8,192 with ``quick``) scored in chunks of 4,096,
as offline scoring and a busy full lane score them. A model's steps/s is what the detector's full lane can
sustain for it alone on one core; the full lane's rate is that of the sum of its models' times.
"""

from __future__ import annotations

import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from marlguard.generator.rollout.execution import DEFAULT_EXECUTION
from marlguard.streams.seeds import seed_range
from marlguard.tools.lab.procs import marlguard_cmd


def _dataset(folder: Path, env: str, name: str, episodes: int, attack: str, rate: float, seed: int):
    from marlguard.streams.datasets.dataset import read_dataset

    path = folder / f"{env}-{name}.parquet"
    subprocess.run(marlguard_cmd("generate", "--env", env, "--episodes", str(episodes), "--attack", attack,
                                 "--rate", str(rate), "--seed", str(seed), "--out", str(path)),
                   check=True, capture_output=True)
    return read_dataset(path)


def _time(fn, n_rows: int, min_s: float = 0.3) -> float:
    """Microseconds per row of ``fn`` (repeated until ``min_s`` has passed)."""
    fn()
    reps, t0 = 0, time.perf_counter()
    while True:
        fn()
        reps += 1
        elapsed = time.perf_counter() - t0
        if elapsed >= min_s:
            return elapsed / reps / n_rows * 1e6


def _policy(folder: Path, env: str) -> Path:
    from marlguard.generator.maddpg.export import export_policy
    from marlguard.generator.maddpg.team import load_shipped

    path = folder / f"{env}-policy.onnx"
    export_policy(load_shipped(env), path)
    return path


def _steps_per_s(model, x: np.ndarray, mask: np.ndarray, rows: int, chunk: int = 4096) -> float:
    """Steps/s of one pass over ``rows`` windows (``x`` repeated), scored ``chunk`` at a time."""
    idx = np.arange(rows) % len(x)
    t0 = time.perf_counter()
    for k in range(0, rows, chunk):
        part = idx[k : k + chunk]
        model.score(x[part], mask[part])
    return rows / (time.perf_counter() - t0)


def model_speeds(env: str, folder: Path, quick: bool) -> list[tuple[str, float, float, float]]:
    from marlguard.detector.models.registry import REGISTRY
    from marlguard.detector.windows import windows_of

    n = 100 if quick else 300
    clean = windows_of(_dataset(folder, env, "clean", n, "none", 0.0, seed_range("demo/bench_models_clean").start))
    attacked = windows_of(_dataset(folder, env, "random50", n, "random", 0.5,
                                   seed_range("demo/bench_models_attacked").start))
    x, mask = np.concatenate([clean.x, attacked.x]), np.concatenate([clean.mask, attacked.mask])
    y = np.concatenate([np.zeros(len(clean), bool), attacked.y])
    is_clean = np.concatenate([np.ones(len(clean), bool), np.zeros(len(attacked), bool)])
    rows, big = [], min(4096, len(clean))
    for name in sorted(REGISTRY):
        cls = REGISTRY[name]
        params = {"epochs": 1} if cls.has_epochs else {}
        if cls.needs_policy:  # the owner's detector reads the shipped team's policy, exported
            params.update(policy=str(_policy(folder, env)), execution="soft")
        model = cls(env=env, **params).fit(x, mask, y, is_clean)
        live = _time(lambda m=model: m.score(clean.x[:128], clean.mask[:128]), 128)
        offline = _time(lambda m=model: m.score(clean.x[:big], clean.mask[:big]), big)
        rows.append((name, live, offline, _steps_per_s(model, clean.x, clean.mask, 8_192 if quick else 220_000)))
    return rows


def offline_scoring(env: str, folder: Path, quick: bool) -> list[tuple[str, int, float]]:
    """(what, rows, seconds) of scoring a clean dataset with the shipped set, windows built from the file:
    the whole set, then its primary alone (when the set holds more than it)."""
    from marlguard.detector.modelsets.model_set import load_model_set
    from marlguard.detector.modelsets.shipped import shipped_model_set_dir
    from marlguard.detector.offline.scoring import score_dataset

    ds = _dataset(folder, env, "offline", 880 if quick else 8800, "none", 0.0, seed_range("demo/bench_offline").start)
    whole = load_model_set(shipped_model_set_dir(env, DEFAULT_EXECUTION))
    sets = [(f"shipped {env} model set ({len(whole.models)} models)", whole)]
    if len(whole.models) > 1:
        primary = load_model_set(shipped_model_set_dir(env, DEFAULT_EXECUTION), [whole.primary])
        sets.append((f"its primary {whole.primary} alone", primary))
    out = []
    for what, ms in sets:
        t0 = time.perf_counter()
        score_dataset(ds, ms)
        out.append((what, len(ds), time.perf_counter() - t0))
    return out


def recording_cost(env: str, folder: Path, episodes: int = 20) -> float:
    """Milliseconds to write one flagged episode's recording (the live detector's episode state)."""
    from marlguard.detector.live.episodes import EpisodeTracker
    from marlguard.detector.modelsets.model_set import load_model_set
    from marlguard.detector.modelsets.shipped import shipped_model_set_dir
    from marlguard.detector.recording.recorder import write_recording
    from marlguard.generator.attacks import make_attack
    from marlguard.generator.maddpg.team import load_shipped
    from marlguard.generator.rollout.loop import RolloutConfig, rollout
    from marlguard.streams.envspec import env_spec

    ms = load_model_set(shipped_model_set_dir(env, DEFAULT_EXECUTION))
    batch = next(rollout(load_shipped(env), make_attack("random", 0.5), RolloutConfig(episodes=episodes, batch=episodes)))
    tracker = EpisodeTracker(env_spec(env), ms.window, keep_steps=True)
    eps = [tracker.begin(batch.begin(k)) for k in range(episodes)]
    for t in range(batch.length):
        for k, ep in enumerate(eps):
            tracker.step(batch.step(k, t)[0])
            x, m = tracker.windows([(ep, t)])
            score = float(ms.scores(x, m)[ms.primary][0])
            ep.scores.append({ms.primary: score})
            ep.flagged_at.append(t)
            ep.blamed.append(0)
    ends = batch.ends()
    t0 = time.perf_counter()
    for k, ep in enumerate(eps):
        write_recording(folder / f"bench-{k}.rrd", ep, ends[k], ms)
    return (time.perf_counter() - t0) / episodes * 1e3


def run_models_bench(quick: bool = False, env: str = "spread") -> None:
    with tempfile.TemporaryDirectory(prefix="marlguard-bench-") as tmp:
        folder = Path(tmp)
        speeds = model_speeds(env, folder, quick)
        offline = offline_scoring(env, folder, quick)
        rec_ms = recording_cost(env, folder)
    print(f"detector models ({env}): microseconds per step, one thread (fitted on a small set for timing only)")
    print(f"  {'model':18s} {'live batch 128':>15s} {'offline 4096':>13s} {'steps/s':>10s}  (one pass of "
          f"{8_192 if quick else 220_000:,} steps)")
    for name, live, offline_us, rate in speeds:
        print(f"  {name:18s} {live:15.1f} {offline_us:13.1f} {rate:10,.0f}")
    for k, (what, rows, seconds) in enumerate(offline):
        target = "target < 60 s" if k == 0 else "target >= 200,000 rows/s"
        print(f"offline scoring, {what}: {rows} rows in {seconds:.2f} s = {rows / seconds:,.0f} rows/s "
              f"(220,000 steps in {seconds / rows * 220_000:.1f} s; {target})")
    print(f"rerun recording of a flagged 25-step episode: {rec_ms:.1f} ms")
