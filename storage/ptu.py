"""PicoQuant time-tag files: import PTU / PT2 / PT3, export PTU (PicoHarp 300 T2).

Import
------
:func:`read_ptu` reads PTU files with any record type of :mod:`storage.tttr_records`
(PicoHarp 300, HydraHarp v1/v2, TimeHarp 260 N/P, MultiHarp / PicoHarp 330; T2 and T3) and
legacy PicoHarp 300 ``.pt2``/``.pt3`` files (the kind is read from the file's first bytes,
not its name).  Photons come out as int64 ticks of one resolution Q, sorted (stably: equal
ticks keep file order), with 0-based channels; markers separately.

* **T2**: Q is the global resolution (``MeasDesc_GlobalResolution``; 4 ps for PT2 files) and
  a photon's tick is its overflow-corrected time tag: exact.
* **T3**: Q is the TCSPC resolution ``R`` (``MeasDesc_Resolution``, the board resolution of
  PT3 files) and a photon's tick is ``round(nsync·P/R) + dtime`` computed exactly in integers
  (half up), where ``P`` is the sync period as recorded: ``1/TTResult_SyncRate`` (``1/CntRate0``
  for PT3) when that agrees with ``MeasDesc_GlobalResolution`` to 1 ppm, the global
  resolution otherwise.  The absolute time is therefore exact to ±R/2 with respect to the
  recorded sync period (exact when P is a multiple of R); it is only as good as the header's
  sync period.  Marker ticks are ``round(nsync·P/R)``.

Resolutions stored as float32 by the hardware (e.g. ``1.2799999948853724e-10``) are snapped
to 6 significant digits (``1.28e-10``) when within 1e-7 relative of them; the raw values
stay in ``header``.  The exposure is the time the measurement ran (``TTResult_StopAfter``)
checked against the records, see :mod:`storage.exposure`; ``exposure_source`` says which.

Channels are numbered as ptufile numbers them: 0-based record channels, i.e. the PicoHarp 300
T2 record channel (0 = its sync input, 1..4 the routed detectors), the PicoHarp 300 T3
routing channel minus one, and the HydraHarp-family channel field as recorded.

Export
------
:func:`write_ptu` writes PicoHarp 300 T2 records (``0x00010203``) with the standard header,
inserting an overflow record per 210698240-tick wrap, so PicoQuant software and ``ptufile``
read the same ticks back.
"""

from __future__ import annotations

import logging
import math
import os
import uuid
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import numpy.typing as npt

from fluxprobe.errors import InputError, StorageError, StreamError
from fluxprobe.probing.phase import exact_resolution
from fluxprobe.probing.stream import Stream
from fluxprobe.probing.t2codec import T2Encoder

from ._zarrio import software_version
from .exposure import LAST_RECORD, measured_exposure
from .pt3 import IDENT, parse_legacy_header
from .ptu_checks import check_dtimes, check_header, check_sync_rate, float_tag, int_tag, number_tag
from .ptu_header import MAGIC, TagType, encode_tags, parse_header, tdatetime_now
from .tttr_records import PICOHARP_T2_WRAP, RECORD_TYPES, decode_records, is_t3

log = logging.getLogger(__name__)

__all__ = ["TimeTagData", "ptu_to_stream", "read_ptu", "sync_ticks", "write_ptu"]

PICOHARP_T2 = 0x00010203
PICOHARP_T3 = 0x00010303
PT2_RESOLUTION = Fraction(4, 10**12)
_BLOCK = 1 << 22  # records decoded at a time (bounds the decoder's temporary memory)


@dataclass
class TimeTagData:
    """Photons and markers of one PicoQuant file.

    Attributes
    ----------
    path : Path
    ticks : int64[M]
        Photon times in ticks of :attr:`resolution`, sorted ascending.
    channels : uint8[M]
        0-based detector channel of each photon.
    marker_ticks : int64[K]
        Marker times in ticks, sorted.
    marker_channels : uint8[K]
        Marker bit mask (1..15); 0 for a sync event (HydraHarp-family T2 files).
    resolution : Fraction
        Exact tick length in seconds.
    exposure_ticks : int
        Length of the measurement in ticks (> last photon tick).
    exposure_source : str
        Where the exposure came from (:mod:`storage.exposure`): ``"TTResult_StopAfter"``,
        ``"MeasDesc_AcquisitionTime"`` or ``"last record"``.
    record_end_ticks : int
        End of the last record (event or overflow) in ticks, over all channels.
    mode : int
        2 for T2, 3 for T3.
    record_type : int
        PTU record type code (PT2/PT3 files: the PicoHarp 300 code).
    header : dict
        All header fields / tags as recorded.
    sync_period : Fraction or None
        T3: sync period P in seconds.
    nsync, dtime : int64[M] or None
        T3: overflow-corrected sync count and start-stop time of each photon.
    n_overflows, n_invalid : int
        Overflow records, and records that fit no rule of the format.
    """

    path: Path
    ticks: np.ndarray
    channels: np.ndarray
    marker_ticks: np.ndarray
    marker_channels: np.ndarray
    resolution: Fraction
    exposure_ticks: int
    mode: int
    record_type: int
    header: dict = field(repr=False)
    sync_period: Fraction | None = None
    nsync: np.ndarray | None = field(default=None, repr=False)
    dtime: np.ndarray | None = field(default=None, repr=False)
    n_overflows: int = 0
    n_invalid: int = 0
    exposure_source: str = "last record"
    record_end_ticks: int = 0

    @property
    def resolution_s(self) -> float:
        """Tick length in seconds (float)."""
        return float(self.resolution)

    @property
    def exposure_s(self) -> float:
        """Exposure in seconds (display only)."""
        return float(self.exposure_ticks * self.resolution)

    @property
    def record_type_name(self) -> str:
        return RECORD_TYPES[self.record_type][0]

    def to_stream(self, channel: int | None = None) -> Stream:
        """The photons as a :class:`probing.stream.Stream` (optionally one channel).

        A file without photons whose header records the time it ran (``TTResult_StopAfter``
        or ``MeasDesc_AcquisitionTime``, :mod:`storage.exposure`) is a stream without
        timestamps of that exposure (dc = 0); without such a time it is refused."""
        t, c = self.ticks, self.channels
        if t.size == 0 and self.exposure_ticks > 0 and self.exposure_source != LAST_RECORD:
            return Stream(
                t, self.resolution, self.exposure_ticks * self.resolution,
                exposure_source=self.exposure_source,
            )  # fmt: skip
        if channel is not None:
            keep = c == int(channel)
            if not keep.any():
                present = sorted(np.unique(c).tolist())
                raise StreamError(
                    f"{self.path}: no photons on channel {channel}; channels present: {present}"
                )
            t, c = t[keep], c[keep]
        if t.size == 0:
            raise StreamError(
                f"{self.path}: file holds no photons and no measurement time "
                "(TTResult_StopAfter): nothing says how long it saw nothing"
            )
        return Stream(
            t,
            self.resolution,
            self.exposure_ticks * self.resolution,
            c,
            exposure_source=self.exposure_source,
        )


def _snap(x: float) -> Fraction:
    """A float32-recorded resolution as an exact value (6 significant digits if close)."""
    if not math.isfinite(x) or x <= 0:
        raise InputError(f"resolution {x!r} is not a positive number")
    s = float(f"{x:.6g}")
    return exact_resolution(s if abs(s - x) <= 1e-7 * x else x)


def sync_ticks(nsync: np.ndarray, ratio: Fraction) -> np.ndarray:
    """``round(nsync·ratio)`` (half up) exactly, for int64 ``nsync`` ≥ 0.

    Parameters
    ----------
    nsync : int64[N]
        Sync counts.
    ratio : Fraction
        Sync period in ticks, P/R.
    """
    nsync = np.asarray(nsync, dtype=np.int64)
    p, q = ratio.numerator, ratio.denominator
    a, b = divmod(p, q)
    top = int(nsync.max()) if nsync.size else 0
    if top * (a + 1) >= 2**62:
        raise StorageError(f"sync count {top} × period {float(ratio)} ticks exceeds int64")
    if 2 * q * q + q < 2**63:
        h, lo = np.divmod(nsync, np.int64(q))
        return nsync * np.int64(a) + h * np.int64(b) + (2 * lo * np.int64(b) + q) // (2 * q)
    out = [(2 * int(n) * p + q) // (2 * q) for n in nsync.tolist()]  # exact, slow path
    return np.array(out, dtype=np.int64)


def _read_records(
    fh: BinaryIO, path: Path, offset: int, declared: int, file_size: int, allow_truncated: bool
) -> np.ndarray:
    available = (file_size - offset) // 4
    if (file_size - offset) % 4 and declared <= 0:
        log.warning("%s: trailing %d bytes ignored", path, (file_size - offset) % 4)
    if 0 < declared < available or (declared == available and (file_size - offset) % 4):
        log.warning(
            "%s: %d bytes after the %d records the header announces; ignored",
            path,
            file_size - offset - 4 * declared,
            declared,
        )
    if declared <= 0:
        if declared < 0 or available:  # 0 announced and 0 there (a dark file) agree
            log.warning(
                "%s: header gives %d records; reading the %d in the file", path, declared, available
            )
        count = available
    elif declared > available:
        if not allow_truncated:
            raise StorageError(
                f"{path}: file is truncated: the header announces {declared} "
                f"records, the file holds {available}"
            )
        log.warning("%s: truncated, reading %d of %d records", path, available, declared)
        count = available
    else:
        count = declared
    if count == 0:
        return np.zeros(0, np.uint32)
    try:  # mapped, not read: records are decoded block by block
        return np.memmap(path, dtype="<u4", mode="r", offset=offset, shape=(count,))
    except (OSError, ValueError) as exc:  # pragma: no cover - the file changed under us
        raise StorageError(f"{path}: cannot map the records: {exc}") from None


#: :func:`_open_header`: header, records, rectype, R, P, and the raw acquisition and
#: stop-after times (ms; None where absent)
_Header = tuple[
    dict[str, Any], np.ndarray, int, Fraction, Fraction | None, float | None, float | None
]


def _open_header(path: Path, allow_truncated: bool) -> _Header:
    """Parse either header kind (the parts of :data:`_Header`)."""
    try:
        file_size = path.stat().st_size
        fh = open(path, "rb")  # noqa: SIM115 - closed below
    except FileNotFoundError:
        raise StorageError(f"{path}: no such file") from None
    except OSError as exc:
        raise StorageError(f"{path}: cannot open: {exc.strerror or exc}") from None
    with fh:
        head = fh.read(16)
        fh.seek(0)
        if head[:8] == MAGIC:
            hdr, offset = parse_header(fh, path, file_size)
            rectype = hdr.get("TTResultFormat_TTTRRecType")
            if rectype not in RECORD_TYPES:
                mode = hdr.get("Measurement_Mode")
                what = "a histogram (not time-tag) file" if mode == 0 else "unsupported"
                code = f"0x{rectype:08x}" if isinstance(rectype, int) else repr(rectype)
                raise StorageError(f"{path}: record type {code} is {what}")
            bits = hdr.get("TTResultFormat_BitsPerRecord", 32)
            if bits is not None and bits not in (0, 32) or isinstance(bits, bool):
                raise StorageError(f"{path}: unsupported BitsPerRecord {bits!r}")
            if bits != 32:
                log.warning("%s: TTResultFormat_BitsPerRecord = %r; read as 32", path, bits)
            declared = int_tag(path, hdr, "TTResult_NumberOfRecords")
            declared = -1 if declared is None else declared
            records = _read_records(fh, path, offset, declared, file_size, allow_truncated)
            t3 = is_t3(rectype)
            try:
                if t3:
                    r = _snap(float_tag(hdr, "MeasDesc_Resolution"))
                    g = float_tag(hdr, "MeasDesc_GlobalResolution")
                    if not (math.isfinite(g) and g > 0):
                        raise InputError(f"MeasDesc_GlobalResolution {g!r} is not positive")
                    rate = int_tag(path, hdr, "TTResult_SyncRate")
                    check_sync_rate(path, rate, g)
                    if rate is not None and rate > 0 and abs(1.0 / rate - g) <= 1e-6 * g:
                        p = Fraction(1, rate)
                    else:
                        p = exact_resolution(g)
                else:
                    r, p = _snap(float_tag(hdr, "MeasDesc_GlobalResolution")), None
            except (KeyError, TypeError, ValueError, InputError) as exc:
                raise StorageError(f"{path}: header lacks a valid resolution tag ({exc})") from None
            check_header(path, hdr, rectype, r, legacy=False)
            acq_ms = number_tag(path, hdr, "MeasDesc_AcquisitionTime")
            stop_ms = number_tag(path, hdr, "TTResult_StopAfter")
        elif head.startswith(IDENT):
            hdr, offset = parse_legacy_header(fh, path, file_size)
            t3 = hdr["MeasurementMode"] == 3
            rectype = PICOHARP_T3 if t3 else PICOHARP_T2
            records = _read_records(
                fh, path, offset, int(hdr["Records"]), file_size, allow_truncated
            )
            if t3:
                try:
                    r = _snap(float(hdr["Board_Resolution"]) * 1e-9)
                except InputError:
                    raise StorageError(
                        f"{path}: invalid board resolution {hdr['Board_Resolution']!r} ns"
                    ) from None
                rate = int(hdr["CntRate0"])
                if rate <= 0:
                    raise StorageError(
                        f"{path}: header gives no sync rate (CntRate0 = "
                        f"{rate}); T3 times cannot be made absolute"
                    )
                p = Fraction(1, rate)
            else:
                r, p = PT2_RESOLUTION, None
            check_header(path, hdr, rectype, r, legacy=True)
            acq_ms, stop_ms = hdr.get("AcquisitionTime"), hdr.get("StopAfter")
        else:
            raise StorageError(
                f"{path}: not a PicoQuant PTU, PT2 or PT3 file (starts with {head[:8]!r})"
            )
    return hdr, records, rectype, r, p, acq_ms, stop_ms


def read_ptu(
    path: str | Path, channel: int | None = None, *, allow_truncated: bool = False
) -> TimeTagData:
    """Read the photons and markers of a PicoQuant PTU, PT2 or PT3 file.

    Parameters
    ----------
    path : str or Path
        The file.
    channel : int, optional
        Keep only the photons of this 0-based detector channel.
    allow_truncated : bool
        Read the records present in a file shorter than its header says (logged), instead
        of raising.

    Returns
    -------
    TimeTagData
        Ticks (int64, sorted), channels, markers, exact resolution, header.

    Raises
    ------
    StorageError
        One line naming the file: missing, not a PicoQuant time-tag file, corrupt header,
        truncated, unsupported record type.
    """
    path = Path(path)
    hdr, records, rectype, r, p, acq_ms, stop_ms = _open_header(path, allow_truncated)
    t3 = is_t3(rectype)
    times, dtimes, chans, mtimes, mcodes_l = [], [], [], [], []
    carry = n_overflows = n_invalid = n_back = 0
    last = -1  # time of the last photon or marker record so far (file order)
    for start in range(0, records.size, _BLOCK):
        dec = decode_records(
            np.asarray(records[start : start + _BLOCK]), rectype, overflow_start=carry
        )
        carry = dec.overflow_end
        n_overflows += dec.n_overflows
        n_invalid += dec.n_invalid
        photon = dec.photon
        is_marker = (dec.marker > 0) | dec.sync
        # T2 time tags / T3 sync counts never decrease (PicoHarp T2 markers: to 16 ticks)
        events = dec.time[photon | is_marker] >> (4 if rectype == PICOHARP_T2 else 0)
        if events.size:
            n_back += int((np.diff(events) < 0).sum()) + int(events[0] < last)
            last = int(events[-1])
        times.append(dec.time[photon])
        chans.append(dec.channel[photon].astype(np.uint8))
        if t3:
            assert dec.dtime is not None  # T3 records carry it
            dtimes.append(dec.dtime[photon])
        mtimes.append(dec.time[is_marker])
        mcodes_l.append(np.where(dec.sync[is_marker], 0, dec.marker[is_marker]).astype(np.uint8))
    del records
    if n_invalid:
        log.warning(
            "%s: %d records fit no rule of record type 0x%08x and were skipped",
            path,
            n_invalid,
            rectype,
        )

    if n_back:
        log.warning(
            "%s: %d records go back in time (damaged records); events sorted by time",
            path,
            n_back,
        )

    def cat(parts: list[np.ndarray], dtype: type[np.generic]) -> np.ndarray:
        return np.concatenate(parts) if parts else np.zeros(0, dtype)

    channels = cat(chans, np.uint8)
    mcodes = cat(mcodes_l, np.uint8)
    nsync = dtime = None
    if t3:
        assert p is not None  # a T3 file's sync period (_open_header)
        ratio = p / r
        nsync = cat(times, np.int64)
        dtime = cat(dtimes, np.int64)
        check_dtimes(path, dtime, r, p)
        ticks = sync_ticks(nsync, ratio) + dtime
        mticks = sync_ticks(cat(mtimes, np.int64), ratio)
    else:
        ticks = cat(times, np.int64)
        mticks = cat(mtimes, np.int64)
    if ticks.size > 1 and (np.diff(ticks) < 0).any():
        order = np.argsort(ticks, kind="stable")
        ticks, channels = ticks[order], channels[order]
        if nsync is not None and dtime is not None:  # T3
            nsync, dtime = nsync[order], dtime[order]
    if mticks.size > 1 and (np.diff(mticks) < 0).any():
        order = np.argsort(mticks, kind="stable")
        mticks, mcodes = mticks[order], mcodes[order]
    # end of the records over all channels: last event, or the overflows' accumulated time
    wrapped = int(sync_ticks(np.array([carry]), ratio)[0]) if t3 else int(carry)
    record_end = max(
        int(ticks[-1]) + 1 if ticks.size else 0,
        int(mticks[-1]) + 1 if mticks.size else 0,
        wrapped,
    )
    n_events = int(ticks.size + mticks.size)
    if channel is not None:
        keep = channels == int(channel)
        if not keep.any():
            present = sorted(np.unique(channels).tolist())
            raise StreamError(
                f"{path}: no photons on channel {channel}; channels present: {present}"
            )
        ticks, channels = ticks[keep], channels[keep]
        if nsync is not None and dtime is not None:  # T3
            nsync, dtime = nsync[keep], dtime[keep]
    if ticks.size and ticks[0] < 0:  # pragma: no cover - decoders never produce this
        raise StorageError(f"{path}: negative photon time")
    exposure = measured_exposure(
        path,
        resolution=r,
        record_end_ticks=record_end,
        last_photon_tick=int(ticks[-1]) if ticks.size else None,
        n_events=n_events,
        stop_after_ms=stop_ms,
        acquisition_ms=acq_ms,
    )
    log.debug("%s: %d photons, %d markers, Q = %s s", path, ticks.size, mticks.size, r)
    return TimeTagData(
        path=path,
        ticks=np.ascontiguousarray(ticks, np.int64),
        channels=channels,
        marker_ticks=np.ascontiguousarray(mticks, np.int64),
        marker_channels=mcodes,
        resolution=r,
        exposure_ticks=exposure.ticks,
        mode=3 if t3 else 2,
        record_type=rectype,
        header=hdr,
        sync_period=p,
        nsync=nsync,
        dtime=dtime,
        n_overflows=n_overflows,
        n_invalid=n_invalid,
        exposure_source=exposure.source,
        record_end_ticks=exposure.record_end_ticks,
    )


def ptu_to_stream(path: str | Path, channel: int | None = None) -> Stream:
    """A PicoQuant PTU/PT2/PT3 file's photons as a :class:`probing.stream.Stream`."""
    return read_ptu(path).to_stream(channel)


# ---------------------------------------------------------------------------- export
def _t2_tags(
    n_records: int, q: Fraction, acq_ms: int, sync_rate_hz: int, comment: str
) -> list[tuple[str, int, int, Any]]:
    """The header tags of a PicoHarp 300 T2 file (:func:`write_ptu`, :func:`iter_ptu`)."""
    return [
        ("File_GUID", -1, TagType.AnsiString, "{" + str(uuid.uuid4()).upper() + "}"),
        ("File_CreatingTime", -1, TagType.TDateTime, tdatetime_now()),
        ("File_Comment", -1, TagType.AnsiString, comment),
        ("CreatorSW_Name", -1, TagType.AnsiString, "fluxprobe"),
        ("CreatorSW_Version", -1, TagType.AnsiString, software_version()),
        ("Measurement_Mode", -1, TagType.Int8, 2),
        ("Measurement_SubMode", -1, TagType.Int8, 0),
        ("HW_Type", -1, TagType.AnsiString, "PicoHarp"),
        ("HW_InpChannels", -1, TagType.Int8, 2),
        ("MeasDesc_BinningFactor", -1, TagType.Int8, 1),
        ("MeasDesc_Offset", -1, TagType.Int8, 0),
        ("MeasDesc_AcquisitionTime", -1, TagType.Int8, acq_ms),
        ("MeasDesc_GlobalResolution", -1, TagType.Float8, float(q)),
        ("MeasDesc_Resolution", -1, TagType.Float8, float(q)),
        ("TTResult_SyncRate", -1, TagType.Int8, int(sync_rate_hz)),
        ("TTResult_StopAfter", -1, TagType.Int8, acq_ms),
        ("TTResult_StopReason", -1, TagType.Int8, 0),
        ("TTResult_NumberOfRecords", -1, TagType.Int8, n_records),
        ("TTResultFormat_TTTRRecType", -1, TagType.Int8, PICOHARP_T2),
        ("TTResultFormat_BitsPerRecord", -1, TagType.Int8, 32),
    ]


def write_ptu(
    path: str | Path,
    ticks: npt.ArrayLike,
    resolution_s: float | Fraction | str = 4e-12,
    *,
    channels: npt.ArrayLike | None = None,
    marker_ticks: npt.ArrayLike | None = None,
    marker_channels: npt.ArrayLike | None = None,
    sync_rate_hz: int = 0,
    exposure_s: float | None = None,
    comment: str = "",
    overwrite: bool = False,
) -> Path:
    """Export photons to a PTU file of PicoHarp 300 T2 records.

    Parameters
    ----------
    path : str or Path
        File to write (written to a temporary name and renamed into place).
    ticks : int[M]
        Photon times in ticks, sorted ascending, ≥ 0.
    resolution_s : float, Fraction or str
        Tick length in seconds, recorded as ``MeasDesc_GlobalResolution`` and
        ``MeasDesc_Resolution`` (PicoHarp 300 hardware uses 4 ps).
    channels : int[M], optional
        Channel of each photon, 0..4 (default 0).
    marker_ticks, marker_channels : int[K], optional
        Markers: times and bit masks 1..15.  PicoHarp T2 markers carry their bits in the
        low 4 bits of the time tag, so a marker's time reads back with those bits replaced.
    sync_rate_hz : int
        ``TTResult_SyncRate`` to record.
    exposure_s : float, optional
        ``MeasDesc_AcquisitionTime``; default the end of the last photon's tick.
    comment : str
        ``File_Comment``.
    overwrite : bool
        Replace an existing file.

    Returns
    -------
    Path
    """
    path = Path(path)
    q = exact_resolution(resolution_s)
    t = np.asarray(ticks)
    if t.ndim != 1 or (t.size and t.dtype.kind not in "iu"):
        raise InputError("ticks must be a 1-D integer array")
    t = t.astype(np.int64)
    if t.size and (t.min() < 0 or (np.diff(t) < 0).any()):
        raise StreamError("ticks must be non-negative and sorted ascending")
    c = np.zeros(t.size, np.int64) if channels is None else np.asarray(channels, np.int64)
    if c.shape != t.shape or (c.size and (c.min() < 0 or c.max() > 4)):
        raise InputError("channels must match ticks and lie in 0..4 (PicoHarp 300 T2)")
    mt = np.zeros(0, np.int64) if marker_ticks is None else np.asarray(marker_ticks, np.int64)
    mc = (
        np.ones(mt.size, np.int64)
        if marker_channels is None
        else np.asarray(marker_channels, np.int64)
    )
    if mc.shape != mt.shape or (mc.size and (mc.min() < 1 or mc.max() > 15)):
        raise InputError("marker_channels must match marker_ticks and lie in 1..15")
    if mt.size and mt.min() < 0:
        raise InputError("marker ticks must be non-negative")
    if path.exists() and not overwrite:
        raise StorageError(f"{path}: already exists (pass overwrite=True)")
    times = np.concatenate([t, mt])
    codes = np.concatenate([c << 28, (15 << 28) | mc])
    order = np.argsort(times, kind="stable")
    times, codes = times[order], codes[order]
    n_records = times.size + (int(times[-1]) // PICOHARP_T2_WRAP if times.size else 0)
    last = int(times[-1]) + 1 if times.size else 0
    if exposure_s is None:
        exposure_s = float(last * q)
    acq_ms = max(0, math.ceil(float(exposure_s) * 1000.0))
    tags = _t2_tags(n_records, q, acq_ms, sync_rate_hz, comment)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.partial")
    try:
        with open(tmp, "wb") as fh:
            fh.write(encode_tags(tags))
            enc, written, block = T2Encoder(), 0, 1 << 22
            for s in range(0, times.size, block):
                tt, cc = times[s : s + block], codes[s : s + block]
                is_m = (cc >> 28) == 15
                recs = enc.encode(
                    tt[~is_m],
                    cc[~is_m] >> 28,
                    int(tt[-1]) + 1,
                    marker_ticks=tt[is_m],
                    marker_bits=cc[is_m] & 0xF,
                )
                recs.astype("<u4").tofile(fh)
                written += recs.size
            assert written == n_records
        os.replace(tmp, path)
    except OSError as exc:
        raise StorageError(f"{path}: cannot write: {exc.strerror or exc}") from None
    finally:
        if tmp.exists():
            tmp.unlink()
    log.info(
        "%s: wrote %d photons, %d markers as PicoHarp T2 (%d records)",
        path,
        t.size,
        mt.size,
        n_records,
    )
    return path


def iter_ptu(
    chunks: Iterable[tuple[npt.ArrayLike, npt.ArrayLike]],
    resolution_s: float | Fraction | str,
    *,
    n_photons: int,
    last_tick: int,
    exposure_s: float | None = None,
    comment: str = "",
) -> Iterator[bytes]:
    """The bytes of the PTU file :func:`write_ptu` writes for the same photons (no markers),
    from photons given a chunk at a time: the header, then each chunk's records.

    Parameters
    ----------
    chunks : iterable of (int64[m], int[m])
        Photon ticks (sorted ascending across chunks, >= 0) and channels (0..4).
    resolution_s : float, Fraction or str
        Tick length, s.
    n_photons : int
        Photons in all the chunks (the header's record count needs it first).
    last_tick : int
        The last photon's tick (ignored when ``n_photons`` is 0).
    exposure_s : float, optional
        ``MeasDesc_AcquisitionTime``; default the end of the last photon's tick.
    comment : str
        ``File_Comment``.

    Yields
    ------
    bytes
        The header, then one piece per chunk.

    Raises
    ------
    StreamError
        Ticks unsorted or negative, or not ``n_photons`` of them ending at ``last_tick``.
    """
    q = exact_resolution(resolution_s)
    n_records = n_photons + (int(last_tick) // PICOHARP_T2_WRAP if n_photons else 0)
    if exposure_s is None:
        exposure_s = float((int(last_tick) + 1) * q) if n_photons else 0.0
    acq_ms = max(0, math.ceil(float(exposure_s) * 1000.0))
    yield encode_tags(_t2_tags(n_records, q, acq_ms, 0, comment))
    enc, seen, prev = T2Encoder(), 0, -1
    for ticks, channels in chunks:
        t = np.asarray(ticks, dtype=np.int64)
        if not t.size:
            continue
        c = np.asarray(channels, dtype=np.int64)
        if c.shape != t.shape or c.min() < 0 or c.max() > 4:
            raise InputError("channels must match ticks and lie in 0..4 (PicoHarp 300 T2)")
        if t[0] < max(prev, 0) or (np.diff(t) < 0).any():
            raise StreamError("ticks must be non-negative and sorted ascending")
        prev, seen = int(t[-1]), seen + t.size
        yield enc.encode(t, c, prev + 1).astype("<u4").tobytes()
    if seen != n_photons or (seen and prev != int(last_tick)):
        raise StreamError(f"{seen} photons ending at tick {prev}, announced {n_photons}")


def header_summary(data: TimeTagData) -> dict[str, Any]:
    """A few header facts, JSON-friendly, for store metadata and logs."""
    return {
        "file": str(data.path),
        "record_type": f"0x{data.record_type:08x}",
        "record_type_name": data.record_type_name,
        "mode": f"T{data.mode}",
        "resolution": str(data.resolution),
        "sync_period": None if data.sync_period is None else str(data.sync_period),
    }
