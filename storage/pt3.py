"""Legacy PicoHarp 300 files: PT2 (T2 mode) and PT3 (T3 mode), file format version 2.0.

The fixed binary header (PicoQuant's ``Read_PT2``/``Read_PT3`` demos) is an ASCII part
(identifier ``"PicoHarp 300"``, format version, creator, time, comment), a binary part
(measurement mode, acquisition time in ms, ...), one board header (hardware, sync divider,
TCSPC resolution in ns as float32, ...) and a TTTR header (sync rate ``CntRate0`` in Hz,
number of records, image header size), followed by the records, which have the PTU
PicoHarp 300 T2/T3 layouts.

Time bases: a PT2 time tag counts 4 ps (the PicoHarp 300's fixed T2 resolution); a PT3
record's sync count advances once per ``1/CntRate0`` s (the sync period as recorded) and its
start-stop time counts the board ``Resolution``.
"""

from __future__ import annotations

import struct
from pathlib import Path
from typing import Any, BinaryIO

from fluxprobe.errors import StorageError

__all__ = ["IDENT", "parse_legacy_header"]

IDENT = b"PicoHarp 300"

_ASCII = [
    ("Ident", 16),
    ("FormatVersion", 6),
    ("CreatorName", 18),
    ("CreatorVersion", 12),
    ("FileTime", 18),
    ("CRLF", 2),
    ("CommentField", 256),
]
_BINARY = [
    "Curves",
    "BitsPerRecord",
    "RoutingChannels",
    "NumberOfBoards",
    "ActiveCurve",
    "MeasurementMode",
    "SubMode",
    "RangeNo",
    "Offset",
    "AcquisitionTime",
    "StopAt",
    "StopOnOvfl",
    "Restart",
    "DispLinLog",
    "DispTimeFrom",
    "DispTimeTo",
    "DispCountsFrom",
    "DispCountsTo",
]
_TTTR = [
    "ExtDevices",
    "Reserved1",
    "Reserved2",
    "CntRate0",
    "CntRate1",
    "StopAfter",
    "StopReason",
    "Records",
    "ImgHdrSize",
]


def _text(b: bytes) -> str:
    return b.split(b"\x00", 1)[0].decode("latin-1").strip()


def parse_legacy_header(fh: BinaryIO, path: Path, file_size: int) -> tuple[dict[str, Any], int]:
    """Read the header of a PicoHarp 300 PT2/PT3 file.

    Returns
    -------
    header : dict
        Every header field by its PicoQuant name (board fields prefixed ``Board_``).
    offset : int
        Byte offset of the first record.
    """

    def read(n: int) -> bytes:
        data = fh.read(n)
        if len(data) < n:
            raise StorageError(f"{path}: PicoHarp 300 file header is truncated")
        return data

    def ints(names: list[str]) -> None:
        for name, v in zip(
            names, struct.unpack(f"<{len(names)}i", read(4 * len(names))), strict=True
        ):
            hdr[name] = v

    hdr: dict[str, Any] = {}
    for name, n in _ASCII:
        hdr[name] = _text(read(n))
    if not hdr["Ident"].startswith("PicoHarp 300"):
        raise StorageError(f"{path}: not a PicoHarp 300 PT2/PT3 file")
    ints(_BINARY)
    hdr["DispCurves"] = [list(struct.unpack("<2i", read(8))) for _ in range(8)]
    hdr["Params"] = [list(struct.unpack("<3f", read(12))) for _ in range(3)]
    ints(["RepeatMode", "RepeatsPerCurve", "RepeatTime", "RepeatWaitTime"])
    hdr["ScriptName"] = _text(read(20))
    boards = []
    n_boards = hdr["NumberOfBoards"]
    if not 1 <= n_boards <= 4:
        raise StorageError(f"{path}: header is corrupt (NumberOfBoards = {n_boards})")
    for _ in range(n_boards):
        b: dict[str, Any] = {"HardwareIdent": _text(read(16)), "HardwareVersion": _text(read(8))}
        for name, v in zip(
            [
                "HardwareSerial",
                "SyncDivider",
                "CFDZeroCross0",
                "CFDLevel0",
                "CFDZeroCross1",
                "CFDLevel1",
            ],
            struct.unpack("<6i", read(24)),
            strict=True,
        ):
            b[name] = v
        b["Resolution"] = struct.unpack("<f", read(4))[0]
        b["RouterModelCode"], b["RouterEnabled"] = struct.unpack("<2i", read(8))
        b["RtChannels"] = [list(struct.unpack("<6i", read(24))) for _ in range(4)]
        boards.append(b)
    for k, v in boards[0].items():
        hdr[f"Board_{k}"] = v
    ints(_TTTR)
    n_img = hdr["ImgHdrSize"]
    if n_img < 0 or fh.tell() + 4 * n_img > file_size:
        raise StorageError(f"{path}: header is corrupt (ImgHdrSize = {n_img})")
    hdr["ImgHdr"] = list(struct.unpack(f"<{n_img}i", read(4 * n_img)))
    if hdr["BitsPerRecord"] != 32:
        raise StorageError(f"{path}: unsupported BitsPerRecord {hdr['BitsPerRecord']}")
    if hdr["MeasurementMode"] not in (2, 3):
        raise StorageError(
            f"{path}: measurement mode {hdr['MeasurementMode']} is not T2 (2) or T3 (3)"
        )
    return hdr, fh.tell()
