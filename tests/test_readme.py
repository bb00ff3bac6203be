"""The README's two commands run as written: the first here, the second by .ci/run."""

from __future__ import annotations

import re
import subprocess

import pytest

from tests.conftest import REPO


def readme_commands() -> list[str]:
    text = (REPO / "README.md").read_text()
    section = text.split("## Two commands on a fresh machine", 1)[1].split("\n## ", 1)[0]
    return [block.strip() for block in re.findall(r"```\n(.*?)```", section, re.S)]


def test_readme_shows_exactly_two_commands():
    assert readme_commands() == ["make demo", "make test"]


def test_ci_runs_the_readme_test_command_then_the_slow_tests():
    ci = (REPO / ".ci" / "run").read_text().splitlines()
    commands = [line.strip() for line in ci if line.strip() and not line.lstrip().startswith(("#", "echo", "set ", "cd "))]
    assert commands[:2] == [readme_commands()[1], "make test-slow"]


@pytest.mark.timeout(300)
def test_first_command_runs_as_written():
    res = subprocess.run(readme_commands()[0], shell=True, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    assert "demo: 5000 steps judged" in res.stdout and "recordings of alarmed episodes" in res.stdout
    assert "clean" in res.stdout and "timed black-box 25%" in res.stdout  # episode alarms per run, a mix of attacks
