"""Little-endian primitives of the binary codec: a bounds-checked reader and a writer.

The reader raises only :class:`CodecError`; it never lets ``struct.error``, ``UnicodeDecodeError`` or a
numpy error escape, so decoding arbitrary bytes fails with one error type.
"""

from __future__ import annotations

import struct

import numpy as np

from marlguard.streams.errors import CodecError

_U8, _I8, _U16, _U32, _U64, _F64 = (struct.Struct(f"<{c}") for c in "BbHIQd")
MAX_STRING = 1024
"""Longest string field in bytes (UTF-8)."""


class Reader:
    """Reads fields from ``data[start:end]`` in order, checking bounds on every read."""

    def __init__(self, data: bytes, start: int, end: int, what: str):
        self.data, self.pos, self.end, self.what = data, start, end, what

    def _take(self, n: int, field: str) -> int:
        if n < 0 or self.pos + n > self.end:
            raise CodecError(
                "truncated",
                f"{self.what}.{field} needs {n} bytes at offset {self.pos}, record body ends at {self.end}",
            )
        at = self.pos
        self.pos += n
        return at

    def _unpack(self, st: struct.Struct, field: str):
        return st.unpack_from(self.data, self._take(st.size, field))[0]

    def u8(self, field: str) -> int:
        return self._unpack(_U8, field)

    def i8(self, field: str) -> int:
        return self._unpack(_I8, field)

    def u16(self, field: str) -> int:
        return self._unpack(_U16, field)

    def u32(self, field: str) -> int:
        return self._unpack(_U32, field)

    def u64(self, field: str) -> int:
        return self._unpack(_U64, field)

    def f64(self, field: str) -> float:
        value = self._unpack(_F64, field)
        if value != value or value in (float("inf"), float("-inf")):
            raise CodecError("nonfinite", f"{self.what}.{field} is {value}")
        return value

    def string(self, field: str) -> str:
        n = self.u16(field)
        if n > MAX_STRING:
            raise CodecError("string", f"{self.what}.{field} is {n} bytes long, the limit is {MAX_STRING}")
        raw = self.data[self._take(n, field) : self.pos]
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError as err:
            raise CodecError("string", f"{self.what}.{field} is not UTF-8 ({err.reason})") from None

    def array(self, dtype: np.dtype, count: int, field: str) -> np.ndarray:
        """``count`` values of ``dtype``, read-only, every one finite."""
        dtype = np.dtype(dtype)
        at = self._take(count * dtype.itemsize, field)
        arr = np.frombuffer(self.data, dtype=dtype, count=count, offset=at)
        if not np.isfinite(arr).all():
            bad = int(np.flatnonzero(~np.isfinite(arr))[0])
            raise CodecError("nonfinite", f"{self.what}.{field}[{bad}] is {arr[bad]}")
        return arr

    def finish(self) -> None:
        if self.pos != self.end:
            raise CodecError("trailing", f"{self.what} has {self.end - self.pos} unread bytes after its last field")


class Writer:
    """Appends little-endian fields to a list of byte chunks."""

    def __init__(self):
        self.parts: list[bytes] = []

    def u8(self, v: int) -> None:
        self.parts.append(_U8.pack(v))

    def i8(self, v: int) -> None:
        self.parts.append(_I8.pack(v))

    def u16(self, v: int) -> None:
        self.parts.append(_U16.pack(v))

    def u32(self, v: int) -> None:
        self.parts.append(_U32.pack(v))

    def u64(self, v: int) -> None:
        self.parts.append(_U64.pack(v))

    def f64(self, v: float) -> None:
        self.parts.append(_F64.pack(v))

    def string(self, s: str) -> None:
        raw = s.encode("utf-8")
        if len(raw) > MAX_STRING:
            raise CodecError("string", f"string of {len(raw)} bytes exceeds the limit of {MAX_STRING}")
        self.parts.append(_U16.pack(len(raw)))
        self.parts.append(raw)

    def array(self, arr: np.ndarray, dtype) -> None:
        self.parts.append(np.ascontiguousarray(arr, dtype=np.dtype(dtype).newbyteorder("<")).tobytes())

    def body(self) -> bytes:
        return b"".join(self.parts)
