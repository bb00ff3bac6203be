"""The error types of the streams contract.

Every failure to decode bytes raises :class:`CodecError`; every unusable dataset file raises
:class:`DatasetError`. Both carry a one-line message that says what is wrong and where, so that commands
can print ``str(err)`` and exit non-zero instead of showing a traceback from inside a library.
"""


class StreamsError(Exception):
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
