"""The one error hierarchy of marlguard: every error raised on purpose derives from :class:`MarlguardError`.

Each carries a one-line message that says what is wrong and where, and the exit code the command returns
for it: 2 for a user error (bad input: a flag, a file, a dataset, a model), 1 for a runtime failure (a router
that does not answer, a child process that died). ``marlguard.tools.cli.main`` catches the base class once and
prints ``marlguard <command>: error: <message>``; nothing else in the command prints errors.

The hierarchy lives in streams because both sides raise it and neither may import the other.
"""


class MarlguardError(Exception):
    """Base class of every error marlguard raises on purpose. ``exit_code``: what the command returns."""

    exit_code = 2


class UsageError(MarlguardError, ValueError):
    """Input that cannot be used as given: a flag, a combination of flags, an argument's value."""


class RuntimeFailure(MarlguardError):
    """Something that failed while running, not because of the input: an unreachable router, a dead child."""

    exit_code = 1


class ArtifactError(MarlguardError, ValueError):
    """A shipped or trained artifact (team, model set, black-box models, adversary, calibration table) that
    cannot be loaded: missing, corrupt (checksum), or made for another team."""


class StreamsError(MarlguardError):
    """Base class of every error marlguard.streams raises on purpose."""


class CodecError(StreamsError, ValueError):
    """Bytes that are not a valid record. ``reason`` is a short stable code used for reject counters."""

    def __init__(self, reason: str, message: str):
        super().__init__(f"{reason}: {message}")
        self.reason = reason


class DatasetError(StreamsError):
    """A Parquet dataset that cannot be read or written, with the file named in the message."""


class ConfigError(StreamsError):
    """A Zenoh or marlguard configuration that cannot be used."""


class ConnectError(ConfigError):
    """A Zenoh session that could not be opened (router unreachable, credentials refused): a runtime failure."""

    exit_code = 1
