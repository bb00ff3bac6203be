"""What a put says about itself beside its payload: when it was sent, and who sent it (SCHEMA.md, Keys).

The **source** of a message is what a detector binds an episode to (the source of its begin). A marlguard
publisher names itself in Zenoh's source info: its publisher's global id (the session's Zenoh id and an
entity id) and a sequence number. The source is the session's Zenoh id, so the begin, step and end
publishers of one session are one source. A plain client that cannot set source info (a session put in
any binding, or a binding without the option) names itself in the attachment instead: 16 bytes of its own
choosing after the send time. A message with neither is *anonymous* (source ``None``), a source like any
other: an anonymous begin binds its episode to anonymous steps.

Both are claims the publisher makes; nothing on the wire proves them. They stop an injector that does not
copy them; one that copies another publisher's ids (anyone allowed to subscribe can read them) is stopped
only by authentication and the access-control list on the data keys (acl.py).
"""

from __future__ import annotations

import struct
import time

import zenoh

_STAMP = struct.Struct("<Q")
PUBLISHER_ID_SIZE = 16  # bytes after the send time in a plain client's attachment


def stamp(now_ns: int | None = None, publisher_id: bytes | None = None) -> bytes:
    """The attachment: the send time (8 bytes), then, for a plain client, its 16-byte publisher id."""
    head = _STAMP.pack(time.time_ns() if now_ns is None else now_ns)
    if publisher_id is None:
        return head
    if len(publisher_id) != PUBLISHER_ID_SIZE:
        raise ValueError(f"a publisher id is {PUBLISHER_ID_SIZE} bytes, not {len(publisher_id)}")
    return head + publisher_id


def _raw(attachment) -> bytes:
    return attachment.to_bytes() if hasattr(attachment, "to_bytes") else bytes(attachment)


def read_attachment(attachment) -> tuple[int | None, str | None]:
    """(send time, publisher id as hex) of an attachment; None for what it does not carry."""
    if attachment is None:
        return None, None
    raw = _raw(attachment)
    if len(raw) == _STAMP.size:
        return _STAMP.unpack(raw)[0], None
    if len(raw) == _STAMP.size + PUBLISHER_ID_SIZE:
        return _STAMP.unpack_from(raw)[0], raw[_STAMP.size :].hex()
    return None, None


def read_stamp(attachment) -> int | None:
    """The send time in an attachment, or None when there is none or it is not ours."""
    return read_attachment(attachment)[0]


def source_of(info: zenoh.SourceInfo | None, publisher_id: str | None) -> str | None:
    """The source of a message: the Zenoh id in its source info, else the attachment's publisher id, else
    None (anonymous). Called once a message, never once a record."""
    if info is not None:
        return str(info.source_id.zid)
    return publisher_id


class SourcedPublisher:
    """A Zenoh publisher whose every put carries the send time and names its source (Zenoh source info:
    this publisher's global id and a sequence number that counts its puts)."""

    __slots__ = ("pub", "_id", "_sn")

    def __init__(self, pub: zenoh.Publisher):
        self.pub, self._id, self._sn = pub, pub.id, 0

    def put(self, payload) -> None:
        self._sn += 1
        self.pub.put(payload, attachment=stamp(), source_info=zenoh.SourceInfo(self._id, self._sn))

    @property
    def matching(self) -> bool:
        return self.pub.matching_status.matching

    def undeclare(self) -> None:
        self.pub.undeclare()
