"""The tagged header of PicoQuant PTU files: parse and encode.

A PTU file starts with the magic ``b"PQTTTR\\0\\0"``, an 8-byte version string, then tags
of 48 bytes: a 32-byte NUL-padded identifier, an int32 index (-1 for plain tags), a uint32
type code and an 8-byte value (for strings, arrays and blobs: the byte length of the data
that follows).  ``Header_End`` closes the header; the records follow.
"""

from __future__ import annotations

import datetime as _dt
import logging
import struct
from collections.abc import Iterable
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from fluxprobe.errors import StorageError

__all__ = ["MAGIC", "TagType", "encode_tags", "parse_header"]

MAGIC = b"PQTTTR\x00\x00"
_TAG = struct.Struct("<32siI8s")
log = logging.getLogger("fluxprobe.storage.ptu")
_MAX_TAGS = 100_000
_MAX_BLOB = 1 << 26
_EPOCH = _dt.datetime(1899, 12, 30, tzinfo=_dt.timezone.utc)


class TagType:
    """PTU tag type codes."""

    Empty8 = 0xFFFF0008
    Bool8 = 0x00000008
    Int8 = 0x10000008
    BitSet64 = 0x11000008
    Color8 = 0x12000008
    Float8 = 0x20000008
    TDateTime = 0x21000008
    Float8Array = 0x2001FFFF
    AnsiString = 0x4001FFFF
    WideString = 0x4002FFFF
    BinaryBlob = 0xFFFFFFFF


def _tdatetime(days: float) -> str | float:
    try:
        return (_EPOCH + _dt.timedelta(days=days)).strftime("%Y-%m-%dT%H:%M:%SZ")
    except (OverflowError, ValueError):
        return days


def _printable(b: bytes) -> bool:
    return all(32 <= c < 127 for c in b)


def _text(path: Path, name: str, data: bytes, codec: str) -> str:
    try:
        return data.decode(codec)
    except UnicodeDecodeError:
        log.warning("%s: header tag %r is not valid %s text (damaged header?)", path, name, codec)
        return data.decode(codec, "replace")


def parse_header(fh: BinaryIO, path: Path, file_size: int) -> tuple[dict[str, Any], int]:
    """Read a PTU header from the start of ``fh``.

    Returns
    -------
    tags : dict
        Tag name → value (JSON-friendly: int, float, bool, str, list, None); indexed tags
        become lists ordered by index.  ``"_version"`` holds the file format version.
    offset : int
        Byte offset of the first record.

    Raises
    ------
    StorageError
        One line naming the file, for a wrong magic or a damaged header.
    """
    head = fh.read(16)
    if len(head) < 16 or head[:8] != MAGIC:
        raise StorageError(f"{path}: not a PTU file (magic {head[:8]!r})")
    version = head[8:].rstrip(b"\x00")
    if not _printable(version):
        log.warning("%s: PTU format version %r is not text (damaged header?)", path, version)
    tags: dict[str, Any] = {"_version": version.decode("ascii", "replace")}
    indexed: dict[str, dict[int, Any]] = {}
    for _ in range(_MAX_TAGS):
        raw = fh.read(_TAG.size)
        if len(raw) < _TAG.size:
            raise StorageError(f"{path}: PTU header is truncated (no Header_End tag)")
        ident, idx, typ, val = _TAG.unpack(raw)
        name_b, _, rest = ident.partition(b"\x00")
        name = name_b.decode("ascii", "replace")
        if rest.strip(b"\x00") or not _printable(name_b):
            log.warning("%s: PTU tag identifier %r is damaged; read as %r", path, ident, name)
        if typ == TagType.Empty8:
            value: Any = None
        elif typ == TagType.Bool8:
            value = struct.unpack("<q", val)[0] != 0
        elif typ in (TagType.Int8, TagType.BitSet64, TagType.Color8):
            value = struct.unpack("<q", val)[0]
        elif typ == TagType.Float8:
            value = struct.unpack("<d", val)[0]
        elif typ == TagType.TDateTime:
            value = _tdatetime(struct.unpack("<d", val)[0])
        elif typ in (
            TagType.Float8Array,
            TagType.AnsiString,
            TagType.WideString,
            TagType.BinaryBlob,
        ):
            n = struct.unpack("<q", val)[0]
            if n < 0 or n > _MAX_BLOB or fh.tell() + n > file_size:
                raise StorageError(f"{path}: PTU header is corrupt (tag {name!r} claims {n} bytes)")
            data = fh.read(n)
            if typ == TagType.Float8Array:
                value = np.frombuffer(data[: n - n % 8], "<f8").tolist()
            elif typ == TagType.AnsiString:
                value = _text(path, name, data.split(b"\x00", 1)[0], "utf-8")
            elif typ == TagType.WideString:
                value = _text(path, name, data[: n - n % 2], "utf-16-le").split("\x00", 1)[0]
            else:
                value = f"<{n} bytes>"
        else:
            raise StorageError(
                f"{path}: PTU header is corrupt (tag {name!r} has unknown type 0x{typ:08x})"
            )
        if name == "Header_End":
            break
        if idx >= 0:
            indexed.setdefault(name, {})[idx] = value
        else:
            tags[name] = value
    else:
        raise StorageError(f"{path}: PTU header is corrupt (more than {_MAX_TAGS} tags)")
    for name, items in indexed.items():
        values = [None] * (max(items) + 1) if max(items) < 4096 else []
        for i, v in items.items():
            if i < len(values):
                values[i] = v
        tags[name] = values
    return tags, fh.tell()


def _pad(data: bytes) -> bytes:
    return data + b"\x00" * (8 - len(data) % 8 if len(data) % 8 else 8)


def encode_tags(tags: Iterable[tuple[str, int, int, Any]]) -> bytes:
    """Encode a PTU header: magic, version and the given ``(name, index, type, value)`` tags.

    ``Header_End`` is appended.  Strings are NUL-terminated and padded to 8 bytes.
    """
    out = [MAGIC, b"1.0.00\x00\x00"]
    entries: list[tuple[str, int, int, Any]] = [*tags, ("Header_End", -1, TagType.Empty8, None)]
    for name, idx, typ, value in entries:
        ident = name.encode("ascii")
        if len(ident) > 32:
            raise ValueError(f"PTU tag name too long: {name!r}")
        extra = b""
        if typ == TagType.Empty8:
            val = b"\x00" * 8
        elif typ in (TagType.Bool8, TagType.Int8, TagType.BitSet64, TagType.Color8):
            val = struct.pack("<q", int(value))
        elif typ in (TagType.Float8, TagType.TDateTime):
            val = struct.pack("<d", float(value))
        elif typ == TagType.AnsiString:
            extra = _pad(str(value).encode("utf-8"))
            val = struct.pack("<q", len(extra))
        elif typ == TagType.WideString:
            extra = _pad(str(value).encode("utf-16-le") + b"\x00")
            val = struct.pack("<q", len(extra))
        elif typ == TagType.Float8Array:
            extra = np.asarray(value, "<f8").tobytes()
            val = struct.pack("<q", len(extra))
        else:
            raise ValueError(f"cannot encode PTU tag type 0x{typ:08x}")
        out.append(_TAG.pack(ident, idx, typ, val) + extra)
    return b"".join(out)


def tdatetime_now() -> float:
    """The current time as a PTU TDateTime (days since 1899-12-30)."""
    delta = _dt.datetime.now(_dt.timezone.utc) - _EPOCH
    return delta.total_seconds() / 86400.0
