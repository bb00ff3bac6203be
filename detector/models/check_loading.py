"""The conformance checks of a saved model: the round trip, and loading that never runs what a file asks.

A saved folder holds JSON and zip archives only (npz, torch and skops files are zips); each binary file
replaced by a crafted pickle (and an npz by one holding an object array, a torch file by a pickled object)
must be refused with one ModelLoadError line naming the folder, without running the payload.
"""

from __future__ import annotations

import json
import pickle
import shutil
import tempfile
import warnings
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from marlguard.detector.models.base import ModelLoadError, load_model

if TYPE_CHECKING:
    from marlguard.detector.models.checks import Trial


class _Payload:
    """Unpickling it creates ``marker``: proof that a file's code ran."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (open, (str(self.marker), "w"))


def _saved(trial: Trial, folder: Path) -> Path:
    d, model = trial.data, trial.fitted_copy()
    model.calibrate(d.clean_x, d.clean_mask, fpr=0.05)
    return model.save(folder / "model")


def check_save_load_round_trip(trial: Trial) -> None:
    d = trial.data
    with tempfile.TemporaryDirectory() as tmp:
        folder = _saved(trial, Path(tmp))
        back = load_model(folder)
    model = trial.fitted
    assert type(back) is type(model) and back.get_params(deep=False) == model.get_params(deep=False)
    np.testing.assert_array_equal(back.score(d.test_x, d.test_mask), trial.scores)
    blamed, back_blamed = model.score_and_attribute(d.test_x, d.test_mask)[1], back.score_and_attribute(d.test_x, d.test_mask)[1]
    assert (blamed is None) == (back_blamed is None) and (blamed is None or np.array_equal(blamed, back_blamed))
    assert back.calibrated and back.fpr_ == 0.05


def _one_line_refusal(folder: Path, match: str = "") -> None:
    try:
        with warnings.catch_warnings():  # torch warns about the crafted pickle it refuses
            warnings.simplefilter("ignore")
            load_model(folder)
    except ModelLoadError as err:
        assert str(folder) in str(err) and "\n" not in str(err) and match in str(err), f"refusal not one named line: {err}"
        return
    raise AssertionError(f"a tampered folder loaded ({match or 'payload'})")


def _crafted(path: Path, marker: Path) -> list:
    """Ways to replace ``path`` with content that would run code if unpickled."""
    ways = [lambda: path.write_bytes(pickle.dumps(_Payload(marker)))]
    if path.suffix == ".npz":
        ways.append(lambda: np.savez(path, w=np.array([_Payload(marker)], dtype=object)))
    if path.suffix == ".pt":
        import torch

        ways.append(lambda: torch.save(_Payload(marker), path))
    return ways


def _tampered_copies(saved: Path, tmp: Path, marker: Path):
    """Copies of ``saved``, each with one binary file replaced by one crafted payload."""
    binaries = [p.relative_to(saved) for p in sorted(saved.rglob("*")) if p.is_file() and p.suffix != ".json"]
    for rel in binaries:
        for n in range(len(_crafted(saved / rel, marker))):
            copy = tmp / f"copy-{len(list(tmp.glob('copy-*')))}"
            shutil.copytree(saved, copy)
            (copy / rel).unlink()
            _crafted(copy / rel, marker)[n]()
            yield rel, copy


def check_safe_loading(trial: Trial) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        saved = _saved(trial, tmp)
        for p in (p for p in saved.rglob("*") if p.is_file()):
            assert p.suffix == ".json" or zipfile.is_zipfile(p), f"{p.name}: neither JSON nor a zip archive"
        marker = tmp / "ran"
        for rel, copy in _tampered_copies(saved, tmp, marker):
            _one_line_refusal(copy)
            assert not marker.exists(), f"loading ran code from {rel}"
        meta = json.loads((saved / "model.json").read_text())
        (saved / "model.json").write_text(json.dumps({**meta, "name": "no such model"}))
        _one_line_refusal(saved, "unknown model")
        (saved / "model.json").write_text(json.dumps(meta))
        (saved / "arrays.npz").write_bytes(b"not an npz")
        _one_line_refusal(saved)
