"""Offline scoring speed (issue 14), each fast form beside its reference form in the same run.

Per model of the shipped set: steps/s over one pass of the same clean windows (220,000; 8,800 with
``quick``) in chunks of SCORE_BATCH as offline scoring takes them, in the reference form, then the fast form
(what the model uses by default), and the largest difference between their scores. Then the whole set and
its primary alone through ``score_dataset`` (windows built from the file, flags, attribution): reference, fast
in one thread, fast in WORKERS threads (detector/offline/scoring.py), and the primary's opt-in int8 network;
and the primary's network alone: multiply-accumulates per second on onnxruntime with one and two
threads (the arithmetic ceiling of the primary's steps/s).

Reference forms: the likelihood's torch network, torch models at 8,192 windows a pass (the size before),
scikit-learn's own SVM pipeline and KNN search, windows of the set's whole W.
"""

from __future__ import annotations

import os
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from marlguard.generator.rollout.execution import DEFAULT_EXECUTION
from marlguard.streams.seeds import seed_range

REFERENCE_BATCH = 8192
FAST_FORM = {"likelihood": "onnxruntime MLP (torch at calibration steps)", "knn": "onnxruntime TopK, float32 gap check",
             "svm": "Nystroem folded into the SVM", "binary_lstm": "1,024 windows a pass",
             "predictive_lstm": "1,024 windows a pass", "ensemble": "its LSTMs at 1,024", "dense": "1,024 windows a pass"}


def _parts(model) -> list:
    return [model] + [getattr(model, a) for a in ("binary_", "predictive_") if hasattr(model, a)]


def _reference_attrs(model) -> dict:
    from marlguard.detector.models.torch_base import TorchDetector

    out = {}
    if hasattr(model, "engine"):
        out["engine"] = "torch"
    if hasattr(model, "fast"):
        out["fast"] = False
    if isinstance(model, TorchDetector):
        out["score_batch"] = REFERENCE_BATCH
    return out


@contextmanager
def reference_forms(models):
    """Every model (and its parts) in its reference form for the duration."""
    changed = []
    for part in (p for m in models for p in _parts(m)):
        for attr, value in _reference_attrs(part).items():
            changed.append((part, attr, attr in vars(part), getattr(part, attr)))
            setattr(part, attr, value)
    try:
        yield
    finally:
        for part, attr, own, value in reversed(changed):
            if own:
                setattr(part, attr, value)
            else:
                delattr(part, attr)


def _pass(model, x, mask) -> tuple[np.ndarray, float]:
    from marlguard.detector.offline.scoring import SCORE_BATCH

    model.score(x[:256], mask[:256])  # warm: sessions and indexes are built at first use
    t0, out = time.perf_counter(), []
    for k in range(0, len(x), SCORE_BATCH):
        out.append(model.score(x[k:k + SCORE_BATCH], mask[k:k + SCORE_BATCH]))
    return np.concatenate(out), time.perf_counter() - t0


def model_rows(ms, x, mask) -> list[tuple[str, float, float, float]]:
    """(model, reference s, fast s, max |d score|) per model of the set."""
    rows = []
    for name, model in ms.models.items():
        with reference_forms([model]):
            ref, t_ref = _pass(model, x, mask)
        fast, t_fast = _pass(model, x, mask)
        rows.append((name, t_ref, t_fast, float(np.abs(fast - ref).max())))
    return rows


def _timed_scoring(ds, ms, warm, **kw) -> float:
    from marlguard.detector.offline.scoring import score_dataset

    ms.score_all(*warm)
    t0 = time.perf_counter()
    score_dataset(ds, ms, **kw)
    return time.perf_counter() - t0


def pipeline_rows(ds, sets, warm) -> list[tuple[str, list[tuple[str, float]]]]:
    """(what, [(form, seconds)]) of ``score_dataset`` per (what, model set): the reference forms (windows of the
    set's whole W, one thread), the fast forms in one thread (the form before WORKERS), the fast forms in
    WORKERS threads (the default where a core is free: scoring.default_workers), and for a set of the likelihood alone its opt-in int8 network; each form
    warmed on ``warm`` (a few windows) first."""
    from marlguard.detector.offline.scoring import WORKERS

    rows = []
    for what, ms in sets:
        with reference_forms(ms.models.values()):
            forms = [("reference, 1 thread", _timed_scoring(ds, ms, warm, window=ms.window, workers=1))]
        forms.append(("fast, 1 thread", _timed_scoring(ds, ms, warm, workers=1)))
        forms.append((f"fast, {WORKERS} threads", _timed_scoring(ds, ms, warm, workers=WORKERS)))
        if list(ms.models) == ["likelihood"]:
            model = ms.models["likelihood"]
            model.precision = "int8"
            try:
                forms.append((f"int8 (opt-in), {WORKERS} threads", _timed_scoring(ds, ms, warm, workers=WORKERS)))
            finally:
                del model.precision
        rows.append((what, forms))
    return rows


def network_rates(model, x, mask) -> list[tuple[int, float, float]]:
    """(threads, GMAC/s, agent-steps/s / monitored agents) of the primary's network alone on onnxruntime."""
    from marlguard.detector.models.onnx_mlp import OnnxMLP

    inputs = model._inputs(x[:, -1:], mask[:, -1:])
    macs = sum(w.size for w, _ in OnnxMLP.from_sequential(model.net_).weights)
    out = []
    for threads in (1, 2):
        net = OnnxMLP.from_sequential(model.net_, threads)
        net.logits(inputs[:4096])
        t0 = time.perf_counter()
        net.logits(inputs)
        elapsed = time.perf_counter() - t0
        out.append((threads, len(inputs) * macs / elapsed / 1e9, len(x) / elapsed))
    return out


def _load() -> str:
    return f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"


def run_scoring_bench(quick: bool = False, env: str = "spread") -> None:
    from marlguard.detector.modelsets.model_set import load_model_set
    from marlguard.detector.modelsets.shipped import shipped_model_set_dir
    from marlguard.detector.windows import windows_of
    from marlguard.tools.lab.bench.models import _dataset

    folder = shipped_model_set_dir(env, DEFAULT_EXECUTION)
    with tempfile.TemporaryDirectory(prefix="marlguard-bench-") as tmp:
        ds = _dataset(Path(tmp), env, "offline", 352 if quick else 8800, "none", 0.0,
                      seed_range("demo/bench_offline").start)
        whole = load_model_set(folder)
        primary = load_model_set(folder, [whole.primary])
        w = windows_of(ds, whole.window)
        print(f"offline scoring ({env}, shipped {DEFAULT_EXECUTION} set): {len(w):,} clean windows, reference "
              f"form then fast form in the same run ({_load()})")
        print(f"  {'model':16s} {'reference steps/s':>18s} {'fast steps/s':>13s} {'speed-up':>9s} {'max |d score|':>14s}  fast form")
        for name, t_ref, t_fast, diff in model_rows(whole, w.x, w.mask):
            print(f"  {name:16s} {len(w) / t_ref:18,.0f} {len(w) / t_fast:13,.0f} {t_ref / t_fast:8.1f}x {diff:14.1e}  "
                  f"{FAST_FORM.get(name, '(unchanged)')}")
        sets = [(f"the whole set ({len(whole.models)} models)", whole), (f"its primary {whole.primary} alone", primary)]
        for k, (what, forms) in enumerate(pipeline_rows(ds, sets, (w.x[:256], w.mask[:256]))):
            target = "target <= 60 s for 220,000" if k == 0 else "target >= 200,000 steps/s"
            print(f"score_dataset, {what} ({len(ds):,} steps; {target}):")
            for form, seconds in forms:
                print(f"  {form:32s} {seconds:7.2f} s = {len(ds) / seconds:9,.0f} steps/s ({_load()})")
        for threads, gmac, steps in network_rates(primary.models[whole.primary], w.x, w.mask):
            print(f"primary network alone, onnxruntime {threads} thread{'s' * (threads > 1)}: {gmac:.1f} GMAC/s = "
                  f"{steps:,.0f} steps/s ({_load()})")
