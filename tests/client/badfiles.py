"""Mutants of PicoQuant and .npy files, an independent oracle of their damage, and the CLI's
verdict on each (issue 14, finding 7).

A mutant is *damaged* when an independent check says its records do not decode cleanly:

* ptufile cannot open or decode it, or logs a warning the original did not give;
* the record count/size arithmetic fails: ``file size − data offset ≠ 4·NumberOfRecords``;
* a record fits no rule of its record type (bit arithmetic on the raw words, below);
* photon or marker times (ptufile's overflow-corrected ``time``) decrease;
* a header field the reader uses changed beyond float rounding (record type, resolutions,
  sync rate of T3 files, record count, bits per record, mode), or a header time by more
  than 1 ms and 1 % (a set time that went missing beside an intact stop time is not used).

ptufile's warnings about the indices of descriptive indexed tags are not counted (the real
HydraHarp files give them undamaged; no record depends on those tags).

A mutant whose records still decode cleanly — a flipped bit that leaves a valid, in-order
record, a changed comment — is *clean*: no reader can tell, and it may pass silently.

Legacy PT3 files (which ptufile does not read): the header fields the reader uses, read at
their fixed offsets, the same size and bit arithmetic and time order (:func:`pt3_damage`).

For ``.npy`` files the oracle is ``numpy.load``: it fails, or gives another dtype or shape, or
ticks that are not a sorted non-negative integer array, or the same ticks (clean).

The verdict of ``fluxprobe probe FILE --frequencies 1e3`` (in process, stderr captured):
``refused`` (non-zero exit, exactly one line on stderr), ``warned`` (exit 0, a
``WARNING`` line on stderr), ``silent`` (exit 0, no warning), ``traceback`` or ``bad``
(anything else: several error lines, exit 0 with an error, ...).
"""

from __future__ import annotations

import contextlib
import io
import logging
import struct
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

_TAG = struct.Struct("<32siI8s")
_VAR = {0x2001FFFF, 0x4001FFFF, 0x4002FFFF, 0xFFFFFFFF}
_INT = 0x10000008
_FLOAT = 0x20000008
USED_TAGS = (
    "TTResultFormat_TTTRRecType",
    "TTResultFormat_BitsPerRecord",
    "TTResult_NumberOfRecords",
    "MeasDesc_GlobalResolution",
    "MeasDesc_Resolution",
    "TTResult_SyncRate",
    "Measurement_Mode",
)
TIME_TAGS = ("MeasDesc_AcquisitionTime", "TTResult_StopAfter")


# ------------------------------------------------------------------ header arithmetic
def tag_offsets(raw: bytes) -> dict[str, tuple[int, int]]:
    """``name → (offset of the 48-byte tag, type code)`` of a PTU header (plain tags)."""
    out, pos = {}, 16
    while pos + 48 <= len(raw):
        ident, idx, typ, val = _TAG.unpack_from(raw, pos)
        name = ident.split(b"\x00", 1)[0].decode("ascii", "replace")
        if idx < 0 or name not in out:
            out.setdefault(name, (pos, typ))
        pos += 48
        if typ in _VAR:
            pos += struct.unpack("<q", val)[0]
        if name == "Header_End":
            out["_data"] = (pos, 0)
            break
    return out


def set_tag(raw: bytearray, name: str, value, typ: int | None = None) -> None:
    """Overwrite a tag's 8-byte value (and optionally its type code) in place."""
    pos, old = tag_offsets(bytes(raw))[name]
    typ = old if typ is None else typ
    val = struct.pack("<d", float(value)) if typ == _FLOAT else struct.pack("<q", int(value))
    raw[pos + 36 : pos + 48] = struct.pack("<I", typ) + val


def small_real_ptu(src: Path, n_records: int) -> bytes:
    """A real PTU file cut to its first ``n_records`` records, header made to agree (count,
    and the stop/acquisition times set to the end of the records kept, from ptufile)."""
    import ptufile

    raw = bytearray(src.read_bytes())
    data = tag_offsets(bytes(raw))["_data"][0]
    raw = raw[: data + 4 * n_records]
    set_tag(raw, "TTResult_NumberOfRecords", n_records)
    tmp = src.name  # decode the cut file with ptufile for its last time
    path = Path("/tmp") / f".badfiles-{tmp}-{n_records}-{id(raw)}"
    path.write_bytes(raw)
    lg = logging.getLogger("ptufile")
    old, lg.propagate = lg.propagate, False
    lg.addHandler(h := _Collect())  # the real files' own header notes: not our business
    try:
        with ptufile.PtuFile(path) as f:
            rec = f.decode_records()
            g = f.global_resolution
        end_ms = int(np.ceil((int(rec["time"].max()) + 1) * g * 1000))
    finally:
        lg.removeHandler(h)
        lg.propagate = old
        path.unlink()
    for name in TIME_TAGS:
        if name in tag_offsets(bytes(raw)):
            set_tag(raw, name, end_ms)
    return bytes(raw)


# ------------------------------------------------------------------ the oracle
def _invalid_records(words: np.ndarray, rectype: int) -> int:
    """Records fitting no rule of their type, from the raw bits (PicoQuant's demo readers)."""
    w = words.astype(np.int64)
    if rectype == 0x00010203:  # PicoHarp T2: chan 0..4 photon, 15 special
        ch = w >> 28
        return int(((ch > 4) & (ch < 15)).sum())
    if rectype == 0x00010303:  # PicoHarp T3: chan 1..4 photon, 15 special
        ch = w >> 28
        return int(((ch == 0) | ((ch > 4) & (ch < 15))).sum())
    special = (w >> 31) == 1
    ch = (w >> 25) & 0x3F
    t2 = (rectype & 0xFF00) == 0x0200
    ok = (ch == 63) | ((ch >= 1) & (ch <= 15)) | ((ch == 0) & t2)
    return int((special & ~ok).sum())


@dataclass
class PtuFacts:
    """What ptufile and the arithmetic say about one PicoQuant file."""

    error: str | None
    warnings: frozenset
    tags: dict
    size_ok: bool
    invalid: int
    decreasing: int
    records: np.ndarray | None


class _Collect(logging.Handler):
    def __init__(self):
        super().__init__(logging.WARNING)
        self.msgs: list[str] = []

    def emit(self, record):
        self.msgs.append(record.getMessage().split(" @ ")[0])


def ptu_facts(path: Path) -> PtuFacts:
    """ptufile's reading of ``path`` plus the size and bit arithmetic."""
    import ptufile

    lg = logging.getLogger("ptufile")
    h = _Collect()
    lg.addHandler(h)
    old, lg.propagate = lg.propagate, False
    try:
        with ptufile.PtuFile(path) as f:
            tags = {k: f.tags.get(k) for k in (*USED_TAGS, *TIME_TAGS)}
            rectype = f.tags["TTResultFormat_TTTRRecType"]
            n = int(f.tags["TTResult_NumberOfRecords"])
            size_ok = path.stat().st_size - f._data_offset == 4 * n
            rec = f.decode_records()
            words = np.fromfile(path, "<u4", offset=f._data_offset)
        real = (rec["channel"] >= 0) | (rec["marker"] > 0)
        t = rec["time"][real].astype(np.int64)
        dec = int((np.diff(t) < 0).sum()) if t.size > 1 else 0
        return PtuFacts(
            None, frozenset(h.msgs), tags, size_ok, _invalid_records(words, rectype), dec, rec
        )
    except Exception as exc:  # noqa: BLE001 - any failure of the oracle reader is the fact
        return PtuFacts(f"{type(exc).__name__}: {exc}", frozenset(h.msgs), {}, False, 0, 0, None)
    finally:
        lg.removeHandler(h)
        lg.propagate = old


def _changed(a, b, rel: float) -> bool:
    if a is None or b is None:
        return a is not b
    try:
        a, b = float(a), float(b)
    except (TypeError, ValueError):
        return a != b
    if not (np.isfinite(a) and np.isfinite(b)):
        return not (a == b)
    return abs(a - b) > rel * max(abs(a), abs(b))


#: ptufile's warnings about the indices of descriptive indexed tags (``UsrHeadName``...):
#: the real HydraHarp files give them undamaged, and no record depends on those tags
_INDEX_WARNINGS = ("tag index out of order", "tag with index not in tags")


def ptu_damage(base: PtuFacts, mut: PtuFacts) -> str | None:
    """Why the mutant's records do not decode cleanly, or None (clean)."""
    if mut.error:
        return f"ptufile: {mut.error}"
    new = {w for w in mut.warnings - base.warnings if not w.startswith(_INDEX_WARNINGS)}
    if new:
        return f"ptufile warns: {sorted(new)[0]}"
    if not mut.size_ok:
        return "file size disagrees with the record count"
    if mut.invalid > base.invalid:
        return f"{mut.invalid - base.invalid} invalid records"
    if mut.decreasing > base.decreasing:
        return "times decrease"
    t3 = (int(base.tags["TTResultFormat_TTTRRecType"]) & 0xFF00) == 0x0300
    for k in USED_TAGS:
        if k == "TTResult_SyncRate" and not t3:
            continue  # T2 times do not depend on the sync rate
        if _changed(base.tags.get(k), mut.tags.get(k), 1e-6):
            return f"header {k} changed"
    for k in TIME_TAGS:
        a, b = base.tags.get(k), mut.tags.get(k)
        if (
            k == "MeasDesc_AcquisitionTime"
            and b is None
            and not _changed(base.tags.get(TIME_TAGS[1]), mut.tags.get(TIME_TAGS[1]), 0)
        ):
            continue  # the set time went missing, the stop time is intact: not used
        if _changed(a, b, 0.01) and not (
            isinstance(a, (int, float)) and isinstance(b, (int, float)) and abs(a - b) <= 1
        ):
            return f"header {k} changed"
    return None


def npy_damage(original: np.ndarray, path: Path) -> str | None:
    """Why a mutated ``.npy`` is not the original's clean array, or None."""
    try:
        with warnings.catch_warnings():  # numpy's notes on odd headers: not a failure
            warnings.simplefilter("ignore")
            a = np.load(path, allow_pickle=False)
    except Exception as exc:  # noqa: BLE001
        return f"numpy.load: {type(exc).__name__}"
    if a.dtype != original.dtype or a.shape != original.shape:
        return f"dtype/shape {a.dtype}{a.shape}"
    if not np.array_equal(a, original):
        if a.ndim == 1 and a.size and (a.min() >= 0) and (np.diff(a) >= 0).all():
            return None  # a valid, sorted stream: nothing to tell
        return "ticks not sorted or negative"
    return None


# ------------------------------------------------------------------ legacy PT3 files
#: byte offsets of the PicoHarp 300 PT3 header fields (one board; PicoQuant's Read_PT3)
PT3_INT = {
    "BitsPerRecord": 332,
    "NumberOfBoards": 340,
    "MeasurementMode": 348,
    "AcquisitionTime": 364,
    "CntRate0": 704,
    "StopAfter": 712,
    "Records": 720,
    "ImgHdrSize": 724,
}
PT3_RESOLUTION = 584  # float32, ns
PT3_TIMES = ("AcquisitionTime", "StopAfter")


def pt3_fields(raw: bytes) -> dict:
    """The header fields the reader uses, by offset (None when the file is too short)."""
    if len(raw) < 728:
        return {}
    out = {k: struct.unpack_from("<i", raw, o)[0] for k, o in PT3_INT.items()}
    out["Resolution"] = struct.unpack_from("<f", raw, PT3_RESOLUTION)[0]
    out["Ident"] = raw[:16]
    return out


def _pt3_times(words: np.ndarray) -> tuple[np.ndarray, int]:
    """Overflow-corrected sync counts of photon and marker records; invalid count."""
    w = words.astype(np.int64)
    ch, dt = w >> 28, (w >> 16) & 0xFFF
    overflow = (ch == 15) & ((dt & 0xF) == 0)
    t = np.cumsum(overflow * 65536) + (w & 0xFFFF)
    return t[~overflow & (ch != 0)], _invalid_records(words, 0x00010303)


def small_real_pt3(src: Path, n_records: int) -> bytes:
    """The real PT3 file cut to its first records, count and times made to agree."""
    raw = bytearray(src.read_bytes())
    f = pt3_fields(bytes(raw))
    data = 728 + 4 * f["ImgHdrSize"]
    raw = raw[: data + 4 * n_records]
    struct.pack_into("<i", raw, PT3_INT["Records"], n_records)
    t, _ = _pt3_times(np.frombuffer(bytes(raw[data:]), "<u4"))
    end_ms = int(np.ceil((int(t.max()) + 1) / f["CntRate0"] * 1000))
    for k in PT3_TIMES:
        struct.pack_into("<i", raw, PT3_INT[k], end_ms)
    return bytes(raw)


def pt3_damage(base: bytes, mut: bytes) -> str | None:
    """Why a mutated PT3 file's records do not decode cleanly (header fields by offset,
    size arithmetic, record bits, time order), or None."""
    b, m = pt3_fields(base), pt3_fields(mut)
    if not m:
        return "header cut"
    for k in ("Ident", "BitsPerRecord", "NumberOfBoards", "MeasurementMode", "Records"):
        if b[k] != m[k]:
            return f"header {k} changed"
    for k in ("ImgHdrSize", "CntRate0", "Resolution"):
        if _changed(b[k], m[k], 1e-6):
            return f"header {k} changed"
    for k in PT3_TIMES:
        if abs(b[k] - m[k]) > max(1, 0.01 * abs(b[k])):
            return f"header {k} changed"
    data = 728 + 4 * m["ImgHdrSize"]
    if len(mut) - data != 4 * m["Records"]:
        return "file size disagrees with the record count"
    t, invalid = _pt3_times(np.frombuffer(mut[data:], "<u4"))
    t0, invalid0 = _pt3_times(np.frombuffer(base[data:], "<u4"))
    if invalid > invalid0:
        return f"{invalid - invalid0} invalid records"
    if (np.diff(t) < 0).sum() > (np.diff(t0) < 0).sum():
        return "times decrease"
    return None


def mutate_pt3(raw: bytes, rng: np.random.Generator, kind: str) -> bytes:
    """One mutant of a PT3 file (``tag_value``: an integer field; ``tag_type``: the float32
    resolution)."""
    b = bytearray(raw)
    data = 728 + 4 * pt3_fields(raw)["ImgHdrSize"]
    if kind in ("header_flip", "body_flip", "truncate", "append"):
        lo, hi = (0, data) if kind == "header_flip" else (data, len(b))
        if kind == "header_flip" or kind == "body_flip":
            i = int(rng.integers(lo, hi))
            b[i] ^= 1 << int(rng.integers(0, 8))
        elif kind == "truncate":
            b = b[: int(rng.integers(1, len(b)))]
        else:
            b += rng.integers(0, 256, int(rng.choice([1, 3, 4, 64])), dtype=np.uint8).tobytes()
    elif kind == "tag_value":
        name = str(rng.choice(sorted(PT3_INT)))
        v = [0, -1, 1, 2, 2**31 - 1, -(2**31), int(rng.integers(0, 2**31))]
        struct.pack_into("<i", b, PT3_INT[name], v[int(rng.integers(0, len(v)))])
    else:
        v = [0.0, -0.004, float("nan"), float("inf"), 1e30, 0.0033, 0.008, 1e-30]
        struct.pack_into("<f", b, PT3_RESOLUTION, v[int(rng.integers(0, len(v)))])
    return bytes(b)


# ------------------------------------------------------------------ mutations
def mutate_ptu(raw: bytes, rng: np.random.Generator, kind: str) -> bytes:
    """One mutant of a PTU file of the given kind."""
    b = bytearray(raw)
    offs = tag_offsets(raw)
    data = offs["_data"][0]
    if kind == "header_flip":
        i = int(rng.integers(0, data))
        b[i] ^= 1 << int(rng.integers(0, 8))
    elif kind == "body_flip":
        i = int(rng.integers(data, len(b)))
        b[i] ^= 1 << int(rng.integers(0, 8))
    elif kind == "truncate":
        cut = int(rng.integers(1, len(b)))
        b = b[:cut]
    elif kind == "append":
        n = int(rng.choice([1, 3, 4, 8, 13, 64, 400]))
        b += rng.integers(0, 256, n, dtype=np.uint8).tobytes()
    elif kind == "tag_value":
        name = str(rng.choice([*USED_TAGS, *TIME_TAGS]))
        if name in offs:
            _, typ = offs[name]
            vals = [0, -1, 1, 2**62, -(2**62), int(rng.integers(0, 2**31))]
            if typ == _FLOAT:
                vals = [0.0, -4e-12, float("nan"), float("inf"), 1e300, 1e-300, 3.3e-12, 1.0]
            set_tag(b, name, vals[int(rng.integers(0, len(vals)))])
    elif kind == "tag_type":
        name = str(rng.choice([*USED_TAGS, *TIME_TAGS]))
        if name in offs:
            pos, typ = offs[name]
            new = int(rng.choice([_INT, _FLOAT, 0x4001FFFF, 0xFFFF0008, 0x00000008, 0x12345678]))
            b[pos + 36 : pos + 40] = struct.pack("<I", new)
    return bytes(b)


def mutate_npy(raw: bytes, rng: np.random.Generator, kind: str) -> bytes:
    """One mutant of a ``.npy`` file."""
    b = bytearray(raw)
    hl = 10 + struct.unpack("<H", raw[8:10])[0]
    if kind == "header_flip":
        i = int(rng.integers(0, hl))
        b[i] ^= 1 << int(rng.integers(0, 8))
    elif kind == "body_flip":
        i = int(rng.integers(hl, len(b)))
        b[i] ^= 1 << int(rng.integers(0, 8))
    elif kind == "truncate":
        b = b[: int(rng.integers(1, len(b)))]
    elif kind == "append":
        b += rng.integers(0, 256, int(rng.choice([1, 5, 8, 64])), dtype=np.uint8).tobytes()
    elif kind == "tag_value":  # a header field changed: dtype or shape
        text = raw[10:hl].decode("latin-1")
        subs = [("<i8", "<f8"), ("<i8", ">i8"), ("<i8", "<i4"), ("<i8", "|O")]
        subs += [("(", "(2, "), ("False", "True")]
        a, c = subs[int(rng.integers(0, len(subs)))]
        new = text.replace(a, c, 1)
        new = new[: hl - 10 - 1].ljust(hl - 10 - 1) + "\n" if len(new) >= hl - 10 else new
        b[10:hl] = new.encode("latin-1")[: hl - 10].ljust(hl - 10, b" ")
    elif kind == "tag_type":  # one huge tick (a word set to 2^62 or -1)
        i = int(rng.integers(0, (len(b) - hl) // 8))
        v = [2**62, -1, 2**63 - 1][int(rng.integers(0, 3))]
        b[hl + 8 * i : hl + 8 * i + 8] = struct.pack("<q", v)
    return bytes(b)


KINDS = ("header_flip", "body_flip", "truncate", "append", "tag_value", "tag_type")


# ------------------------------------------------------------------ the CLI's verdict
def cli_verdict(argv: list[str]) -> tuple[str, str]:
    """Run ``fluxprobe`` in process; (verdict, stderr)."""
    from fluxprobe.cli.main import main

    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            rc = main(argv)
        except SystemExit as exc:  # argparse
            rc = exc.code if isinstance(exc.code, int) else 2
        except BaseException as exc:  # noqa: BLE001 - a traceback is the finding
            import traceback

            return "traceback", "".join(traceback.format_exception(exc))
    text = err.getvalue()
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if "Traceback" in text:
        return "traceback", text
    warned = any("WARNING" in ln for ln in lines)
    others = [ln for ln in lines if "WARNING" not in ln and "merging detector" not in ln]
    if rc != 0:
        return ("refused" if len(others) == 1 else "bad"), text
    if others:
        return "bad", text
    return ("warned" if warned else "silent"), text
