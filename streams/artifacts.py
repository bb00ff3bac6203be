"""Files that make up an artifact (a team, black-box models, an adversary, a calibration table, a model set):
checksums, JSON manifests, provenance, and writes that are whole or absent.

- ``sha256_file(path)``, ``sha256_bytes(data)``: hex sha256 digests (files read in 1 MiB chunks).
- ``verify_sha256(path, expected, error)``: the digest, or ``error`` (an :class:`ArtifactError` subclass) in
  one line naming the file when it differs from what its manifest recorded.
- ``atomic_path(path)``: a context giving a temporary path to write ``path``'s content to; on success the
  file is fsynced and moved into place with ``os.replace``, on failure removed. The temporary file keeps
  ``path``'s name inside a directory of a unique name in the target folder, because writers look at the
  name: torch embeds the file's stem in its archive (so a checkpoint's bytes, and a team id, would depend
  on a temporary name) and numpy appends ``.npz`` to a name without it. ``PendingFile`` is the same for a
  writer that stays open; ``is_pending`` tells a leftover of an interrupted write when listing a folder.
- ``write_json`` / ``write_text`` / ``write_bytes``: written atomically; ``read_json`` / ``read_bytes``: read
  (and checked against a sha256 when one is given) with a one-line error naming the file.
- ``provenance(command, wall_time_s)``: command, wall time, package versions and the creation time;
  ``with_provenance(manifest)`` adds the last two to a manifest that lacks them.

Both the generator and the detector use it, so it lives in streams (neither may import the other).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import sys
import tempfile
from collections.abc import Iterator
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path

from marlguard.streams.errors import ArtifactError

CHUNK = 1 << 20
VERSIONED = ("marlguard", "numpy", "torch")  # the packages whose versions a manifest records
PROVENANCE_KEYS = ("versions", "created_at")  # what with_provenance adds


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def sha256_file(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(CHUNK), b""):
            h.update(chunk)
    return h.hexdigest()


def verify_sha256(path: str | Path, expected, error: type[ArtifactError] = ArtifactError) -> str:
    """The file's sha256, or ``error`` in one line when it is not the ``expected`` one of its manifest."""
    digest = sha256_file(path)
    if digest != expected:
        raise _mismatch(path, digest, expected, error)
    return digest


def _mismatch(path, digest: str, expected, error: type[ArtifactError]) -> ArtifactError:
    return error(f"checksum mismatch for {path}: sha256 {digest[:16]}... but the manifest says {str(expected)[:16]}...")


def _fsync(path: Path) -> None:
    with open(path, "rb") as f:
        os.fsync(f.fileno())


def _fsync_dir(folder: Path) -> None:
    """Makes the rename itself durable (where the platform lets a directory be opened)."""
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


class PendingFile:
    """A file written at a temporary ``path`` (the target's name, in a folder of a unique name beside the
    target) until :meth:`commit` fsyncs it and moves it into place; :meth:`abort` removes it (after a
    commit, just the emptied temporary folder). For writers that stay open, such as a Parquet stream."""

    def __init__(self, target: str | Path):
        self.target = Path(target)
        self.target.parent.mkdir(parents=True, exist_ok=True)
        self._folder = Path(tempfile.mkdtemp(prefix=f".{self.target.name}.", suffix=".tmp", dir=self.target.parent))
        self.path = self._folder / self.target.name

    def commit(self) -> Path:
        _fsync(self.path)
        os.replace(self.path, self.target)
        _fsync_dir(self.target.parent)
        self.abort()
        return self.target

    def abort(self) -> None:
        shutil.rmtree(self._folder, ignore_errors=True)


def is_pending(relative: Path) -> bool:
    """Whether a path (relative to an artifact's folder) lies in a PendingFile's temporary folder."""
    return any(part.startswith(".") and part.endswith(".tmp") for part in relative.parts[:-1])


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yields where to write ``path``'s new content; moves it into place only if the block succeeds."""
    pending = PendingFile(path)
    try:
        yield pending.path
        pending.commit()
    finally:
        pending.abort()


def write_bytes(path: str | Path, data: bytes) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_text(path: str | Path, text: str) -> Path:
    return write_bytes(path, text.encode())


def write_json(path: str | Path, obj, indent: int | None = 2, sort_keys: bool = False) -> Path:
    """``obj`` as JSON with a final newline, written atomically."""
    return write_text(path, json.dumps(obj, indent=indent, sort_keys=sort_keys) + "\n")


def read_bytes(path: str | Path, what: str, error: type[ArtifactError] = ArtifactError,
               sha256: str | None = None) -> bytes:
    """The bytes of ``path``, checked against ``sha256`` when given (the same bytes are checked and
    returned, so nothing can change in between), or ``error`` in one line naming the file."""
    path = Path(path)
    if not path.is_file():
        raise error(f"{what} not found: {path}")
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise error(f"unreadable {what} {path}: {e.strerror or e}") from None
    if sha256 is not None and (digest := sha256_bytes(raw)) != sha256:
        raise _mismatch(path, digest, sha256, error)
    return raw


def read_json(path: str | Path, what: str, error: type[ArtifactError] = ArtifactError, missing_ok: bool = False,
              sha256: str | None = None):
    """The parsed JSON of ``path`` (None when absent and ``missing_ok``), or ``error`` in one line naming
    the file: '<what> not found: <path>', a checksum mismatch (``sha256`` given), or 'unreadable <what>
    <path>: <why>'."""
    if missing_ok and not Path(path).is_file():
        return None
    raw = read_bytes(path, what, error, sha256)
    try:
        return json.loads(raw)
    except ValueError as e:
        raise error(f"unreadable {what} {path}: {e}".replace("\n", " ")) from None


def versions() -> dict[str, str]:
    """Python's and the installed versions of the packages in ``VERSIONED`` (absent ones left out)."""
    out = {"python": sys.version.split()[0]}
    for name in VERSIONED:
        with contextlib.suppress(metadata.PackageNotFoundError):
            out[name] = metadata.version(name)
    return out


def provenance(command: str | None = None, wall_time_s: float | None = None) -> dict:
    """What made an artifact: the command, its wall time (s), the versions in use and when (UTC)."""
    out: dict = {} if command is None else {"command": command}
    if wall_time_s is not None:
        out["wall_time_s"] = round(float(wall_time_s), 1)
    return {**out, "versions": versions(), "created_at": datetime.now(UTC).isoformat(timespec="seconds")}


def with_provenance(manifest: dict) -> dict:
    """``manifest`` with ``versions`` and ``created_at`` added where it has none (its own keys win)."""
    return {**manifest, **{k: v for k, v in provenance().items() if k not in manifest}}


POLICY_FILE_FORMAT = "marlguard-policy/1"
"""The format of an exported team policy (ONNX graph of log pi + JSON sidecar): written by the generator's
``marlguard export-policy``, read by the detector's ``policy_file``; here because neither imports the other."""
