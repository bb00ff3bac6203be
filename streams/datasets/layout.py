"""Where a dataset's files lie (``streams/DATASET.md``), and writing its folder whole or not at all.

A dataset is a folder holding ``steps.parquet``, ``episodes.parquet`` and ``dataset.json``. It is built
under a temporary name beside its target and renamed into place when complete, so a reader sees a whole
dataset or none; what it replaces (an earlier dataset, a single-file dataset, an empty folder) is removed
only after the new one is in place. A folder that is not a dataset is never replaced.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from marlguard.streams.errors import DatasetError

STEPS_FILE = "steps.parquet"
EPISODES_FILE = "episodes.parquet"
META_FILE = "dataset.json"
FORMAT = "marlguard-dataset"


def is_dataset_folder(path: Path) -> bool:
    return (Path(path) / META_FILE).is_file()


def check_writable(path) -> Path:
    """Fails early, with the place named, when a dataset could not be written at ``path``."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        probe = path.with_name(f".{path.name}.{os.getpid()}.probe")
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as err:
        raise DatasetError(f"{path}: cannot write a dataset there ({err.strerror or err})") from None
    _check_replaceable(path)
    return path


def _check_replaceable(path: Path) -> None:
    if path.is_dir() and not is_dataset_folder(path) and any(path.iterdir()):
        raise DatasetError(f"{path}: is a folder that is not a marlguard dataset (no {META_FILE}); not replacing it")


class PendingFolder:
    """A dataset folder written at ``path`` (a unique hidden name beside ``target``) until :meth:`commit`
    fsyncs its files and moves it into place; :meth:`abort` removes it."""

    def __init__(self, target):
        self.target = check_writable(target)
        self.path = Path(tempfile.mkdtemp(prefix=f".{self.target.name}.", suffix=".tmp", dir=self.target.parent))

    def commit(self) -> Path:
        for f in self.path.iterdir():
            _fsync(f)
        _check_replaceable(self.target)
        parent = self.target.parent
        old = None
        if self.target.exists() or self.target.is_symlink():
            old = Path(tempfile.mkdtemp(prefix=f".{self.target.name}.", suffix=".old", dir=parent))
            os.rename(self.target, old / "replaced")
        os.rename(self.path, self.target)
        _fsync(parent)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        return self.target

    def abort(self) -> None:
        shutil.rmtree(self.path, ignore_errors=True)


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
