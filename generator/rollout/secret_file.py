"""The user-held run secret: a key file read once by a command, held by the generator, never written.

Format (``--secret-file PATH``): one line of 32 to 128 hexadecimal digits (128 to 512 bits), whitespace
around it ignored, nothing else in the file, e.g.

    python -c "import secrets; print(secrets.token_hex(32))" > run.key        (or: openssl rand -hex 32)

The secret keys every random stream of a run (execution draws, attack streams: ``execution.keyed_words``)
and the neutral default run id. Whoever holds the file can reproduce the run exactly; a detector that
reads this code, the records and the datasets cannot recompute when an attack fires. Without a file the
documented lab secret (``execution.DEFAULT_SECRET``) applies: runs are reproducible by anyone, which is what
the shipped results and tests use. A file that cannot be used is refused in one line (UsageError, exit 2)
before any episode runs; the error names the file, never its content.
"""

from __future__ import annotations

import re
from pathlib import Path

from marlguard.streams.errors import UsageError

MIN_HEX, MAX_HEX = 32, 128
MAX_FILE_BYTES = 4096  # a key file is one short line: anything longer is not one
_HEX = re.compile(r"^[0-9a-fA-F]+$")


def read_secret_file(path: str | Path) -> int:
    """The run secret in key file ``path`` (format above); UsageError naming the file otherwise."""
    where = f"--secret-file {path}"
    try:
        raw = Path(path).read_bytes()[: MAX_FILE_BYTES + 1]
    except OSError as err:
        raise UsageError(f"{where}: cannot read it ({err.strerror or type(err).__name__})") from None
    if len(raw) > MAX_FILE_BYTES:
        raise UsageError(f"{where}: longer than {MAX_FILE_BYTES} bytes; a key file is one line of hex digits")
    try:
        text = raw.decode("ascii").strip()
    except UnicodeDecodeError:
        raise UsageError(f"{where}: not ASCII; a key file is one line of {MIN_HEX}-{MAX_HEX} hex digits") from None
    if not _HEX.match(text) or not MIN_HEX <= len(text) <= MAX_HEX:
        raise UsageError(f"{where}: expected one line of {MIN_HEX}-{MAX_HEX} hex digits (128-512 bits), found "
                         f"{_found(text)}")
    secret = int(text, 16)
    if secret == 0:
        raise UsageError(f"{where}: the key is all zeros; draw a random one (secrets.token_hex(32))")
    return secret


def _found(text: str) -> str:
    """What the file holds instead, in words that never repeat its content."""
    if not text:
        return "an empty file"
    if not _HEX.match(text):
        return f"{len(text)} characters, not all hex digits on one line"
    return f"{len(text)} hex digits"
