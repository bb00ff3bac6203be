"""The dependency rules of ARCHITECTURE.md ("Layers"), and lint, checked on the source itself."""

from __future__ import annotations

import ast
import re
import shutil
import subprocess
import sys
import tomllib

import pytest

from tests.conftest import REPO

PACKAGES = ("streams", "generator", "detector", "tools")
FORBIDDEN = {
    "streams": ("marlguard.generator", "marlguard.detector", "marlguard.tools"),
    "generator": ("marlguard.detector", "marlguard.tools"),
    "detector": ("marlguard.generator", "marlguard.tools"),
    # The lab is a library: it never reaches up into the command layer.
    "tools/lab": ("marlguard.tools.cli", "marlguard.tools.commands", "argparse"),
}
# Modules that start marlguard processes on purpose (that is their job); no other library code may.
# `detect --rerun-dir` starts its recorder (`marlguard record`) beside itself.
MAY_START_PROCESSES = ("tools/commands/demo.py", "tools/commands/soak.py", "tools/commands/detect.py",
                       "tools/commands/score_lane.py",  # detect's score lane: started beside it
                       "tools/lab/procs.py", "tools/lab/bench/", "tools/lab/chaos/")


def module_of(path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(["marlguard", *parts])


def imports_of(path, module: str | None = None) -> set[str]:
    """Every module ``path`` imports (and every name it imports from a module, which may be a submodule),
    relative imports resolved against its own package (``module``: its dotted name, default from its path)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    module = module or module_of(path)
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            names.add(module)
            names |= {f"{module}.{a.name}" for a in node.names}
    return names


def test_relative_imports_are_resolved(tmp_path):
    # the checker itself: a relative import that climbs into another package is seen as that package
    fake = tmp_path / "service.py"
    fake.write_text("from ...generator import team\nfrom .episodes import Open\nfrom . import stats\n")
    names = imports_of(fake, "marlguard.detector.live.service")
    assert {"marlguard.generator", "marlguard.generator.team", "marlguard.detector.live.episodes",
            "marlguard.detector.live.stats"} <= names


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_packages_import_only_what_the_architecture_allows(package):
    for path in (REPO / package).rglob("*.py"):
        for name in imports_of(path):
            bad = [f for f in FORBIDDEN[package] if name == f or name.startswith(f + ".")]
            assert not bad, f"{path.relative_to(REPO)} imports {name}"


def test_only_the_demo_soak_bench_and_detect_start_marlguard_processes():
    starts = re.compile(r"marlguard_cmd\(|\"marlguard\.tools\.cli\"|\bchild\(")
    offenders = [str(p.relative_to(REPO)) for folder in PACKAGES for p in (REPO / folder).rglob("*.py")
                 if starts.search(p.read_text())
                 and not str(p.relative_to(REPO)).startswith(MAY_START_PROCESSES)]
    assert not offenders, offenders


def test_ruff_is_clean():
    ruff = shutil.which("ruff", path=str(REPO / ".venv" / "bin")) or shutil.which("ruff")
    if ruff is None:
        pytest.skip("ruff not installed")
    res = subprocess.run([ruff, "check", "--quiet", str(REPO)], capture_output=True, text=True)
    assert res.returncode == 0, res.stdout[-3000:]


def test_complexity_is_limited_for_every_file():
    lint = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["ruff"]["lint"]
    assert {"C901", "PLR0912", "PLR0915"} <= set(lint["select"])
    assert lint["mccabe"]["max-complexity"] <= 10
    assert lint["pylint"]["max-branches"] <= 12 and lint["pylint"]["max-statements"] <= 50
    assert "per-file-ignores" not in lint
    waived = [f"{p.relative_to(REPO)}" for folder in PACKAGES for p in (REPO / folder).rglob("*.py")
              if re.search(r"noqa:[^\n]*(C901|PLR09)", p.read_text())]
    assert not waived, waived
    assert sys.version_info >= (3, 11)


def test_every_subpackage_is_listed_for_installation():
    listed = set(tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {"marlguard." + ".".join(p.parent.relative_to(REPO).parts)
             for folder in PACKAGES for p in (REPO / folder).rglob("__init__.py")}
    assert found - listed == set(), "add these to [tool.setuptools] packages in pyproject.toml"
