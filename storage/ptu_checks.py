"""Sanity checks of a PicoQuant file's header against its type and its records.

Nothing in a PTU header is protected by a checksum: one flipped bit can turn a resolution,
a sync rate or a record count into something else.  The reader (:mod:`storage.ptu`) keeps
what the records and the format rules support and says so in one warning line per finding
(logger ``fluxprobe.storage.ptu``), naming the value it used:

* numeric tags of the wrong type or out of range (:func:`int_tag`);
* ``Measurement_Mode`` against the record type's mode;
* the resolution against the instrument: a multiple 2^k of ``HW_BaseResolution`` (or of the
  PicoHarp 300's 4 ps), and for T2 ``MeasDesc_Resolution`` equal to the global resolution
  (files written by fluxprobe itself may carry any resolution);
* ``TTResult_SyncRate`` against ``MeasDesc_GlobalResolution`` (T3);
* T3 start-stop times against the sync period (:func:`check_dtimes`): a start-stop time
  longer than the period means the resolution or the period is wrong.

Record counts against the file size and the header times against the last record are
checked where they are read (:func:`storage.ptu._read_records`, :mod:`storage.exposure`).
"""

from __future__ import annotations

import logging
import math
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from .tttr_records import RECORD_TYPES

log = logging.getLogger("fluxprobe.storage.ptu")

__all__ = ["check_dtimes", "check_header", "check_sync_rate", "float_tag", "int_tag", "number_tag"]

PICOHARP_BASE = Fraction(4, 10**12)
_PICOHARP = (0x00010203, 0x00010303)


def float_tag(hdr: dict[str, Any], name: str) -> float:
    """A float tag (KeyError when absent, TypeError when not a number)."""
    v = hdr[name]
    if isinstance(v, (bool, str)) or v is None:
        raise TypeError(f"{name} = {v!r} is not a number")
    return float(v)


def number_tag(path: Path, hdr: dict[str, Any], name: str) -> int | float | None:
    """A numeric tag (int or float); None when absent.  A value of another type (a string,
    a bool, no value) is ignored with a warning and reads as absent."""
    if name not in hdr:
        return None
    v = hdr[name]
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return v
    log.warning("%s: %s = %r is not a number; ignored", path, name, v)
    return None


def int_tag(path: Path, hdr: dict[str, Any], name: str) -> int | None:
    """An integer tag as an int; None when absent.  A float holding a whole number is
    accepted with a warning; anything else (a string, a bool, NaN, no value) is ignored with
    a warning and reads as absent."""
    if name not in hdr:
        return None
    v = hdr[name]
    if isinstance(v, int) and not isinstance(v, bool):
        return v
    if isinstance(v, float) and math.isfinite(v) and v == int(v) and abs(v) < 2**63:
        log.warning("%s: %s is a float (%r), not an integer; read as %d", path, name, v, int(v))
        return int(v)
    log.warning("%s: %s = %r is not an integer; ignored", path, name, v)
    return None


def _power_of_two_multiple(r: Fraction, unit: Fraction) -> bool:
    k = r / unit
    if k < 1:
        return False
    n = round(math.log2(float(k)))
    return 0 <= n <= 24 and abs(float(k) - 2**n) <= 1e-6 * 2**n


def check_header(
    path: Path, hdr: dict[str, Any], rectype: int, resolution: Fraction, *, legacy: bool
) -> None:
    """Warn about header values that disagree with the record type or the instrument.

    Parameters
    ----------
    path : Path
        The file (for the warnings).
    hdr : dict
        The parsed header.
    rectype : int
        Record type code.
    resolution : Fraction
        The tick length the reader uses, seconds (T2: global resolution; T3: R).
    legacy : bool
        A PT2/PT3 file (fixed header) rather than a PTU file.
    """
    name, mode = RECORD_TYPES[rectype]
    if not legacy:
        m = hdr.get("Measurement_Mode")
        if m != mode or isinstance(m, bool):
            log.warning(
                "%s: Measurement_Mode = %r disagrees with record type %s; read as T%d "
                "(the record type)",
                path,
                m,
                name,
                mode,
            )
        if mode == 2:
            res = hdr.get("MeasDesc_Resolution", float(resolution))
            if not isinstance(res, float) or not _close(res, float(resolution)):
                log.warning(
                    "%s: MeasDesc_Resolution = %r s disagrees with MeasDesc_GlobalResolution "
                    "in a T2 file; ticks of %s s (the global resolution) used",
                    path,
                    res,
                    _s(resolution),
                )
    if hdr.get("CreatorSW_Name") == "fluxprobe":
        return  # our own export records whatever tick the stream had
    base = hdr.get("HW_BaseResolution")
    unit, what = None, ""
    if isinstance(base, float) and math.isfinite(base) and 1e-15 < base < 1e-6:
        unit, what = Fraction(f"{base:.6g}"), f"HW_BaseResolution {base:.6g} s"
    elif rectype in _PICOHARP and (legacy or str(hdr.get("HW_Type", "")).startswith("PicoHarp")):
        unit, what = PICOHARP_BASE, "the PicoHarp 300's 4 ps"
    if unit is None:
        return
    ok = resolution == unit if (mode == 2 and unit == PICOHARP_BASE) else None
    if ok is None:
        ok = _power_of_two_multiple(resolution, unit)
    if not ok:
        log.warning(
            "%s: resolution %s s is not %s × 2^k as the instrument's are; used as recorded",
            path,
            _s(resolution),
            what,
        )


def check_sync_rate(path: Path, rate: float | None, global_s: float) -> None:
    """T3: warn when ``TTResult_SyncRate`` is missing or disagrees with the global
    resolution (the reader then uses the global resolution as the sync period)."""
    if rate is None or rate <= 0:
        log.warning(
            "%s: no TTResult_SyncRate (%r); sync period %.9g s from MeasDesc_GlobalResolution",
            path,
            rate,
            global_s,
        )
    elif abs(1.0 / rate - global_s) > 1e-6 * global_s:
        log.warning(
            "%s: TTResult_SyncRate = %d Hz disagrees with MeasDesc_GlobalResolution = %.9g s; "
            "sync period from MeasDesc_GlobalResolution",
            path,
            rate,
            global_s,
        )


def check_dtimes(
    path: Path, dtime: np.ndarray | None, resolution: Fraction, sync_period: Fraction
) -> None:
    """T3: warn when start-stop times run past the sync period (by more than 1 %)."""
    if dtime is None or dtime.size == 0:
        return
    top = int(dtime.max())
    if top * resolution > sync_period * Fraction(101, 100):
        log.warning(
            "%s: start-stop times reach %s s, beyond the sync period %s s: the resolution "
            "or the sync period in the header is wrong; used as recorded",
            path,
            _s(top * resolution),
            _s(sync_period),
        )


def _close(a: float, b: float) -> bool:
    return math.isfinite(a) and abs(a - b) <= 1e-6 * abs(b)


def _s(x: float | Fraction) -> str:
    return f"{float(x):.6g}"
