"""The wheel installs the four folders as marlguard.* subpackages, and nothing generic."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from tests.conftest import REPO


@pytest.mark.slow
def test_sdist_ships_the_golden_vectors_and_the_tests(tmp_path):
    import tarfile

    src = tmp_path / "src"
    shutil.copytree(REPO, src, ignore=shutil.ignore_patterns(".venv", ".git", "build", "*.egg-info", "__pycache__", "out"))
    subprocess.run([sys.executable, "-m", "build", "--sdist", "--no-isolation", "--outdir", str(tmp_path), str(src)],
                   check=True, timeout=300, capture_output=True)
    with tarfile.open(next(tmp_path.glob("marlguard-*.tar.gz"))) as sdist:
        names = {n.split("/", 1)[1] for n in sdist.getnames() if "/" in n}
    for needed in ("tests/golden/vectors.json", "tests/golden/messages.json", "tests/golden/rejects.json",
                   "tests/golden/records.py", "tests/golden/wire.py", "tests/test_golden.py", "tests/conftest.py",
                   "tests/hostile.py", "streams/SCHEMA.md", "LICENSE", "ARCHITECTURE.md"):
        assert needed in names, needed


@pytest.mark.slow
def test_wheel_layout_and_import(tmp_path):
    # build from a copy: setuptools leaves build/ and *.egg-info in the source tree
    src = tmp_path / "src"
    shutil.copytree(REPO, src, ignore=shutil.ignore_patterns(".venv", ".git", "build", "*.egg-info", "__pycache__", "out"))
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--no-build-isolation",
                    "-w", str(tmp_path), str(src)], check=True, timeout=300)
    wheel = next(tmp_path.glob("marlguard-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names}
    assert {t for t in tops if not t.endswith(".dist-info")} == {"marlguard"}
    for module in ("streams/codec/frame.py", "streams/SCHEMA.md", "generator/__init__.py", "detector/__init__.py",
                   "tools/cli.py", "generator/teams/spread/team.pt", "generator/teams/deception/manifest.json",
                   "detector/model_sets/soft/spread/manifest.json", "detector/model_sets/soft/deception/ensemble/binary/weights.pt",
                   "detector/model_sets/sampled/deception/manifest.json",
                   "detector/model_sets/sampled/spread/ensemble/binary/weights.pt",
                   "detector/model_sets/sampled/spread/likelihood/weights.pt",
                   "detector/model_sets/owner/sampled/deception/policy/policy.onnx",
                   "detector/model_sets/owner/sampled/spread/policy_check/arrays.npz",
                   "generator/blackbox/replica.py", "generator/blackbox_models/soft/spread/models.pt",
                   "generator/blackbox_models/sampled/deception/manifest.json",
                   "generator/blackbox_models/sampled/deception/action_effect.json",
                   "generator/adversary_policies/sampled/spread/white-agent0.pt",
                   "generator/attacks/calibrations/sampled/manifest.json",
                   "generator/attacks/calibrations/soft/spread_timed_white_m0.json"):
        assert f"marlguard/{module}" in names, module
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    env = {**os.environ, "PYTHONPATH": str(site)}
    code = "import marlguard.streams.codec.frame as c, marlguard.tools.cli; print(c.__file__)"
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=tmp_path, capture_output=True, text=True,
                         check=True).stdout
    assert Path(out.strip()).is_relative_to(site)
    res = subprocess.run([sys.executable, "-m", "marlguard.tools.cli", "--help"], env=env, cwd=tmp_path,
                         capture_output=True, text=True)
    assert res.returncode == 0 and "usage: marlguard" in res.stdout


def test_editable_install_maps_the_folders():
    import marlguard.detector
    import marlguard.generator
    import marlguard.streams
    import marlguard.tools

    for module, folder in ((marlguard.streams, "streams"), (marlguard.generator, "generator"),
                           (marlguard.detector, "detector"), (marlguard.tools, "tools")):
        assert Path(module.__file__).parent == REPO / folder
