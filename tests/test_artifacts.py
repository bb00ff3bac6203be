"""The artifact module: checksums, atomic writes with unique temporary names, manifests and provenance; and
every kind of artifact checked on load, calibration tables included."""

from __future__ import annotations

import hashlib
import json
import shutil
import zipfile
from datetime import datetime

import numpy as np
import pytest
import torch

from marlguard.generator.rollout.execution import EXECUTIONS
from marlguard.streams import artifacts
from marlguard.streams.errors import ArtifactError


def _one_line(err) -> str:
    text = str(err.value)
    assert "\n" not in text, text
    return text


def test_sha256_and_verification(tmp_path):
    path = artifacts.write_bytes(tmp_path / "f.bin", b"marlguard" * 1000)
    digest = hashlib.sha256(b"marlguard" * 1000).hexdigest()
    assert artifacts.sha256_file(path) == digest == artifacts.sha256_bytes(path.read_bytes())
    assert artifacts.verify_sha256(path, digest) == digest
    with pytest.raises(ArtifactError, match="checksum mismatch") as err:
        artifacts.verify_sha256(path, "0" * 64)
    assert str(path) in _one_line(err)
    with pytest.raises(ArtifactError, match="checksum mismatch"):
        artifacts.read_bytes(path, "thing", sha256="0" * 64)


def test_an_atomic_write_is_whole_or_absent_and_leaves_nothing_behind(tmp_path):
    target = tmp_path / "out.json"
    artifacts.write_json(target, {"a": 1})
    with pytest.raises(RuntimeError), artifacts.atomic_path(target) as tmp:
        tmp.write_text('{"a": 2, "half')
        raise RuntimeError("interrupted")
    assert json.loads(target.read_text()) == {"a": 1}  # the old content, untouched
    assert [p.name for p in tmp_path.iterdir()] == ["out.json"]  # no temporary left


def test_temporary_names_are_unique_and_in_the_target_folder(tmp_path):
    target = tmp_path / "models.pt"
    with artifacts.atomic_path(target) as a, artifacts.atomic_path(target) as b:
        assert a != b and a.parent.parent == b.parent.parent == tmp_path
        assert a.name == b.name == "models.pt"  # the name writers look at is kept
        assert artifacts.is_pending(a.relative_to(tmp_path))
        a.write_bytes(b"a")
        b.write_bytes(b"b")
    assert target.read_bytes() == b"a"  # the last one to finish wins, whole
    assert [p.name for p in tmp_path.iterdir()] == ["models.pt"]


def test_writers_that_look_at_the_name_write_the_same_bytes(tmp_path):
    """torch puts the file's stem in its archive, numpy appends .npz to a name without it."""
    payload = {"w": torch.arange(6.0)}
    torch.save(payload, tmp_path / "plain.pt")
    with artifacts.atomic_path(tmp_path / "team.pt") as tmp:
        torch.save(payload, tmp)
    assert zipfile.ZipFile(tmp_path / "team.pt").namelist()[0].startswith("team/")
    direct = tmp_path / "direct"
    direct.mkdir()
    torch.save(payload, direct / "team.pt")
    assert (direct / "team.pt").read_bytes() == (tmp_path / "team.pt").read_bytes()
    with artifacts.atomic_path(tmp_path / "arrays.npz") as tmp:
        np.savez(tmp, x=np.arange(3))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["arrays.npz", "direct", "plain.pt", "team.pt"]


def test_manifests_read_back_or_fail_in_one_line_naming_the_file(tmp_path):
    path = artifacts.write_json(tmp_path / "manifest.json", {"b": [1, 2]}, indent=1)
    assert path.read_text() == json.dumps({"b": [1, 2]}, indent=1) + "\n"
    assert artifacts.read_json(path, "manifest") == {"b": [1, 2]}
    assert artifacts.read_json(tmp_path / "none.json", "manifest", missing_ok=True) is None
    with pytest.raises(ArtifactError, match="manifest not found") as err:
        artifacts.read_json(tmp_path / "none.json", "manifest")
    assert str(tmp_path / "none.json") in _one_line(err)
    path.write_bytes(b"{\n not json\n")
    with pytest.raises(ArtifactError, match="unreadable manifest") as err:
        artifacts.read_json(path, "manifest")
    assert str(path) in _one_line(err)


def test_provenance_says_what_made_an_artifact_and_when():
    p = artifacts.provenance("marlguard x --y", 12.345)
    assert p["command"] == "marlguard x --y" and p["wall_time_s"] == 12.3
    assert {"python", "numpy", "torch", "marlguard"} <= set(p["versions"])
    assert datetime.fromisoformat(p["created_at"]).tzinfo is not None
    kept = artifacts.with_provenance({"created_at": "then", "x": 1})
    assert kept["created_at"] == "then" and kept["x"] == 1 and "versions" in kept
    assert list(kept)[:2] == ["created_at", "x"]  # an artifact's own keys first, as before


def test_every_load_error_is_an_artifact_error():
    from marlguard.detector.models.base import ModelLoadError
    from marlguard.generator.adversary.store import AdversaryLoadError
    from marlguard.generator.attacks.calibration import CalibrationLoadError
    from marlguard.generator.blackbox.store import BlackBoxLoadError
    from marlguard.generator.maddpg.team import TeamLoadError

    for cls in (TeamLoadError, ModelLoadError, BlackBoxLoadError, AdversaryLoadError, CalibrationLoadError):
        assert issubclass(cls, ArtifactError), cls


# -- calibration tables: their recorded sha256 is checked on load -------------------------------------------
def _tables(tmp_path):
    from marlguard.generator.attacks.calibration import table_dir

    root = tmp_path / "calibrations"
    shutil.copytree(table_dir(), root)  # the default execution's tables, which load_table wants by default
    return root


def _team_id(env: str) -> str:
    from marlguard.generator.maddpg.team import shipped_team_dir

    return json.loads((shipped_team_dir(env) / "manifest.json").read_text())["sha256"]


@pytest.mark.parametrize("mode", EXECUTIONS)
def test_every_shipped_table_matches_its_manifest(mode):
    from marlguard.generator.attacks.calibration import load_table, read_manifest, table_dir

    tables = read_manifest(table_dir(mode))["tables"]
    assert tables and set(tables) == {p.name for p in table_dir(mode).glob("*_m*.json")}
    for entry in tables.values():
        assert entry["execution"] == mode
        table = load_table(entry["env"], entry["attack"], entry["setting"], entry["compromised"], _team_id(entry["env"]),
                           execution=mode)
        assert table.team_id == entry["team_id"] and table.execution == mode


def test_a_corrupted_table_is_refused_in_one_line(tmp_path):
    from marlguard.generator.attacks.calibration import CalibrationLoadError, load_table

    root = _tables(tmp_path)
    path = root / "spread_stealthy_white_m0.json"
    table = json.loads(path.read_text())
    table["thresholds"][3] *= 0.5  # still a valid table, just not the calibrated one
    path.write_text(json.dumps(table, indent=1) + "\n")
    with pytest.raises(CalibrationLoadError, match="checksum mismatch") as err:
        load_table("spread", "stealthy", "white", 0, _team_id("spread"), root=root)
    assert str(path) in _one_line(err)


def test_a_table_without_a_recorded_checksum_is_refused(tmp_path):
    from marlguard.generator.attacks.calibration import CalibrationLoadError, load_table

    root = _tables(tmp_path)
    manifest = json.loads((root / "manifest.json").read_text())
    del manifest["tables"]["spread_timed_white_m0.json"]
    (root / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(CalibrationLoadError, match="no sha256 recorded") as err:
        load_table("spread", "timed", "white", 0, _team_id("spread"), root=root)
    assert "spread_timed_white_m0.json" in _one_line(err)
    (root / "manifest.json").write_text("[]")
    with pytest.raises(CalibrationLoadError, match="not an attack calibration manifest"):
        load_table("spread", "timed", "white", 0, _team_id("spread"), root=root)


def test_a_saved_table_records_itself_and_loads(tmp_path):
    from marlguard.generator.attacks.calibration import load_table, read_table, table_dir, table_path

    src = read_table(table_path("deception", "timed", "white", 1, table_dir()))
    src.manifest = {"seed_range": "attack_calibration", "first_seed": 4_000_000, "episodes": 40, "command": "x"}
    path = src.save(tmp_path)
    entry = json.loads((tmp_path / "manifest.json").read_text())["tables"][path.name]
    assert entry["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    assert entry["episodes"] == 40 and "created_at" in entry and entry["team_id"] == src.team_id
    assert load_table("deception", "timed", "white", 1, src.team_id, root=tmp_path).thresholds == src.thresholds
