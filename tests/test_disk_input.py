"""Bad input on disk, through the commands: a one-line error naming the file and the problem, exit 2, no
output left behind, no code run (crafted pickles would create a marker file if they ever were unpickled)."""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import logging
import shutil
import signal
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch

from marlguard.detector.modelsets.shipped import shipped_model_set_dir
from marlguard.generator.rollout.execution import DEFAULT_EXECUTION
from tests.conftest import marlguard

FIXTURE_V1 = Path(__file__).parent / "fixtures" / "dataset_v1_spread.parquet"


class Evil:
    """Unpickling this runs ``open(marker, "w")``: the proof that a loader trusted the file."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return exec, (f"open({self.marker!r}, 'w').close()",)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    path = tmp_path_factory.mktemp("ds") / "ok"
    res = subprocess.run(marlguard("generate", "--env", "spread", "--episodes", "4", "--seed-range", "detector_test",
                                   "--batch", "4", "--out", str(path)), capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    return path


def run_in_process(args) -> tuple[int, str]:
    """(exit status, stderr) of the command run as `marlguard` runs it, in this process: no interpreter
    start-up per case (the first case of every test runs as a process of its own, the way a user runs it)."""
    from marlguard.tools.cli import main

    err, root = io.StringIO(), logging.getLogger()
    handlers, level, on_term = root.handlers[:], root.level, signal.getsignal(signal.SIGTERM)
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            try:
                code = main(list(args))
            except SystemExit as exit_:
                code = exit_.code
    finally:
        root.handlers[:] = handlers  # main() configures logging for a process; give pytest its own back
        root.setLevel(level)
        signal.signal(signal.SIGTERM, on_term)
    return code, err.getvalue()


def run_fails(args, names: str, out: Path | None = None, marker: Path | None = None, timeout=120,
              process: bool = False):
    args = list(map(str, args))
    if process:
        res = subprocess.run(marlguard(*args), capture_output=True, text=True, timeout=timeout)
        code, stderr = res.returncode, res.stderr
    else:
        code, stderr = run_in_process(args)
    lines = stderr.strip().splitlines()
    assert code == 2, (code, stderr[-2000:])
    assert len(lines) == 1 and "error:" in lines[0] and "Traceback" not in stderr, stderr[-2000:]
    assert names in lines[0], (names, lines[0])
    if out is not None:
        assert not out.exists() and not list(out.parent.glob(f"{out.name}*")), f"{out} left behind"
    if marker is not None:
        assert not marker.exists(), "a crafted pickle ran code"
    return lines[0]


# -- datasets -----------------------------------------------------------------------------------------------
# Each takes the good dataset folder and the bad one's path, and leaves a bad dataset there: a folder with
# one file spoilt, or a single file (the layout of version 1, or not a dataset at all).
def _spoil(name: str, how):
    def make(src: Path, dst: Path):
        shutil.copytree(src, dst)
        how(dst / name)
    return make


def _truncated(path: Path):
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def _no_footer(path: Path):
    path.write_bytes(path.read_bytes()[:-9])


def _corrupted(path: Path):
    raw = bytearray(path.read_bytes())
    mid = len(raw) // 3
    raw[mid : mid + 256] = np.random.default_rng(0).integers(0, 256, 256, dtype=np.uint8).tobytes()
    path.write_bytes(bytes(raw))


def _empty(path: Path):
    path.write_bytes(b"")


def _json(src: Path, dst: Path):
    dst.write_text(json.dumps({"not": "a dataset"}))


def _pickle(src: Path, dst: Path):
    torch.save(Evil(dst.parent / "ran"), dst)


def _single_file_truncated(src: Path, dst: Path):
    dst.write_bytes(FIXTURE_V1.read_bytes()[:-100])


DATASETS = {"truncated": _spoil("steps.parquet", _truncated), "no footer": _spoil("steps.parquet", _no_footer),
            "corrupted pages": _spoil("steps.parquet", _corrupted), "empty": _spoil("steps.parquet", _empty),
            "episodes truncated": _spoil("episodes.parquet", _truncated),
            "metadata not JSON": _spoil("dataset.json", _corrupted),
            "single file truncated": _single_file_truncated,
            "JSON named .parquet": _json, "pickle named .parquet": _pickle}


@pytest.mark.parametrize("how", DATASETS)
@pytest.mark.parametrize("command", ["score", "fit"])
def test_a_bad_dataset_is_named_and_nothing_is_written(dataset, tmp_path, how, command):
    bad = tmp_path / "bad.parquet"
    DATASETS[how](dataset, bad)
    out = tmp_path / ("scores.parquet" if command == "score" else "set")
    args = (["score", bad, "--models", shipped_model_set_dir("spread", DEFAULT_EXECUTION), "--out", out] if command == "score" else
            ["fit", "--env", "spread", "--data", bad, "--out", out, "--epochs", "1"])
    run_fails(args, str(bad), out=out, marker=tmp_path / "ran", process=how == next(iter(DATASETS)))


# -- model sets ---------------------------------------------------------------------------------------------
def _copy_set(tmp_path: Path, env: str = "spread") -> Path:
    folder = tmp_path / f"set-{env}"
    shutil.copytree(shipped_model_set_dir(env, DEFAULT_EXECUTION), folder)
    return folder


def _reseal(folder: Path, name: str) -> None:
    """Updates the manifest's checksum of ``name``, as an attacker with write access would."""
    manifest = json.loads((folder / "manifest.json").read_text())
    manifest["files"][name] = hashlib.sha256((folder / name).read_bytes()).hexdigest()
    (folder / "manifest.json").write_text(json.dumps(manifest))


def _flip(folder: Path):
    path = folder / "ensemble/binary/weights.pt"
    raw = bytearray(path.read_bytes())
    raw[len(raw) // 2] ^= 0x10
    path.write_bytes(bytes(raw))
    return "checksum"


def _pickled_weights(folder: Path):
    torch.save(Evil(folder.parent / "ran"), folder / "ensemble/binary/weights.pt")
    _reseal(folder, "ensemble/binary/weights.pt")
    return "weights_only"


def _pickled_arrays(folder: Path):
    with open(folder / "ensemble/predictive/arrays.npz", "wb") as f:
        np.savez(f, w=np.array([Evil(folder.parent / "ran")], dtype=object))
    _reseal(folder, "ensemble/predictive/arrays.npz")
    return "allow_pickle=False"


def _binary_json(folder: Path):
    (folder / "ensemble/model.json").write_bytes(bytes(range(256)))
    _reseal(folder, "ensemble/model.json")
    return "model.json"


def _manifest(text: str):
    def make(folder: Path):
        (folder / "manifest.json").write_text(text)
        return "manifest.json"
    return make


def _other_team(folder: Path):
    manifest = json.loads((folder / "manifest.json").read_text())
    manifest["team_id"] = "ab" * 32
    (folder / "manifest.json").write_text(json.dumps(manifest))
    return "team"


MODEL_SETS = {"bit flip": _flip, "pickled weights": _pickled_weights, "pickled arrays": _pickled_arrays,
              "model.json not JSON": _binary_json, "manifest a list": _manifest("[1, 2]"),
              "manifest without files": _manifest('{"format": "marlguard-model-set/1"}'),
              "manifest not JSON": _manifest("\x00\x01 no"), "other team": _other_team}


@pytest.mark.parametrize("how", MODEL_SETS)
def test_a_bad_model_set_is_named_by_score(dataset, tmp_path, how):
    folder = _copy_set(tmp_path)
    problem = MODEL_SETS[how](folder)
    out = tmp_path / "scores.parquet"
    names = "model set" if how == "other team" else str(folder)  # the set's id and both teams
    line = run_fails(["score", dataset, "--models", folder, "--out", out], names, out=out, marker=tmp_path / "ran",
                     process=how == next(iter(MODEL_SETS)))
    assert problem in line


def test_a_model_set_of_the_other_environment(dataset, tmp_path):
    out = tmp_path / "scores.parquet"
    line = run_fails(["score", dataset, "--models", shipped_model_set_dir("deception", DEFAULT_EXECUTION), "--out", out], "deception", out=out)
    assert "spread" in line


@pytest.mark.parametrize("how", ["pickled weights", "other env"])
def test_detect_refuses_a_bad_model_set_before_it_connects(tmp_path, how):
    folder = _copy_set(tmp_path, "deception") if how == "other env" else _copy_set(tmp_path)
    if how == "pickled weights":
        _pickled_weights(folder)
    run_fails(["detect", "--env", "spread", "--models", folder, "--connect", "tcp/127.0.0.1:9"], str(folder),
              marker=tmp_path / "ran", process=how == "pickled weights")


# -- teams --------------------------------------------------------------------------------------------------
def _copy_team(tmp_path: Path) -> Path:
    from marlguard.generator.maddpg.team import shipped_team_dir

    folder = tmp_path / "team"
    shutil.copytree(shipped_team_dir("spread"), folder)
    return folder


@pytest.mark.parametrize("how", ["pickled checkpoint", "bit flip", "other env"])
def test_generate_refuses_a_bad_team(tmp_path, how):
    folder = _copy_team(tmp_path)
    pt, man = folder / "team.pt", folder / "manifest.json"
    env = "spread"
    if how == "pickled checkpoint":
        torch.save(Evil(tmp_path / "ran"), pt)
        manifest = json.loads(man.read_text())
        manifest["sha256"] = hashlib.sha256(pt.read_bytes()).hexdigest()
        man.write_text(json.dumps(manifest))
    elif how == "bit flip":
        raw = bytearray(pt.read_bytes())
        raw[len(raw) // 2] ^= 1
        pt.write_bytes(bytes(raw))
    else:
        env = "deception"
    out = tmp_path / "gen.parquet"
    run_fails(["generate", "--env", env, "--team", folder, "--episodes", "2", "--out", out], str(folder), out=out,
              marker=tmp_path / "ran", process=how == "pickled checkpoint")


# -- writes that a crash interrupted ------------------------------------------------------------------------
def test_a_write_left_unfinished_in_a_model_set_is_not_part_of_it(tmp_path):
    from marlguard.detector.modelsets.model_set import _digest, load_model_set

    folder = _copy_set(tmp_path)
    pending = folder / "ensemble" / ".model.json.k3j2.tmp"  # what an interrupted atomic write leaves
    pending.mkdir()
    (pending / "model.json").write_text("{half")
    manifest = json.loads((folder / "manifest.json").read_text())
    assert _digest(folder) == manifest["files"]
    again = load_model_set(folder).save(tmp_path / "resaved")
    assert not [p for p in again.rglob("*") if p.name.endswith(".tmp")]  # the save itself leaves nothing behind
    resaved = json.loads((again / "manifest.json").read_text())
    assert set(resaved["files"]) == set(manifest["files"]) and {"versions", "created_at"} <= set(resaved)
    assert load_model_set(again).id == resaved["id"]


def test_score_defaults_to_the_shipped_set_of_the_datasets_env(dataset, tmp_path):
    outs = [tmp_path / "default.parquet", tmp_path / "named.parquet"]
    for out, extra in zip(outs, ([], ["--models", str(shipped_model_set_dir("spread", DEFAULT_EXECUTION))]), strict=True):
        res = subprocess.run(marlguard("score", str(dataset), "--out", str(out), *extra), capture_output=True,
                             text=True, timeout=120)
        assert res.returncode == 0, res.stderr
    import pyarrow.parquet as pq

    assert pq.read_table(outs[0]).equals(pq.read_table(outs[1]))
