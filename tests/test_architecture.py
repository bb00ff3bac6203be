"""The dependency rules of DESIGN.md section 1, and lint, checked on the source itself."""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys

import pytest

from tests.conftest import REPO

FORBIDDEN = {
    "streams": ("marlguard.generator", "marlguard.detector", "marlguard.tools"),
    "generator": ("marlguard.detector", "marlguard.tools"),
    "detector": ("marlguard.generator", "marlguard.tools"),
}


def imports_of(path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_packages_import_only_what_the_architecture_allows(package):
    for path in (REPO / package).rglob("*.py"):
        for name in imports_of(path):
            bad = [f for f in FORBIDDEN[package] if name == f or name.startswith(f + ".")]
            assert not bad, f"{path.relative_to(REPO)} imports {name}"


def test_ruff_is_clean():
    ruff = shutil.which("ruff", path=str(REPO / ".venv" / "bin")) or shutil.which("ruff")
    if ruff is None:
        pytest.skip("ruff not installed")
    res = subprocess.run([ruff, "check", "--quiet", str(REPO)], capture_output=True, text=True)
    assert res.returncode == 0, res.stdout[-3000:]


def test_source_files_stay_small():
    long = [f"{p.relative_to(REPO)} ({n} lines)" for folder in ("streams", "generator", "detector", "tools")
            for p in (REPO / folder).rglob("*.py") if (n := len(p.read_text().splitlines())) > 320]
    assert not long, long
    assert sys.version_info >= (3, 11)


def test_every_subpackage_is_listed_for_installation():
    import tomllib

    listed = set(tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {"marlguard." + ".".join(p.parent.relative_to(REPO).parts)
             for folder in ("streams", "generator", "detector", "tools") for p in (REPO / folder).rglob("__init__.py")}
    assert found - listed == set(), "add these to [tool.setuptools] packages in pyproject.toml"
