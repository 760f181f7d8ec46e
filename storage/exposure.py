"""The exposure a PicoQuant file actually covers: the stop tag, checked against the records.

A measurement is *set* to run for ``MeasDesc_AcquisitionTime`` ms but may be stopped early
(by the user, an overflow, a full buffer); ``TTResult_StopAfter`` (ms) is the time it ran.
PT2/PT3 files hold the same two fields (``AcquisitionTime``, ``StopAfter``) in their binary
header and are treated alike.  The records themselves bound the exposure from below: the
*record end* ``L`` is the end of the last event (photon or marker, ``tick + 1``) or the time
accumulated by the overflow records, whichever is later; ptufile's ``acquisition_time`` is
the same quantity up to the last tick.

Rule (:func:`measured_exposure`): a header time ``S`` is *consistent* with the records when

    L − 1 ms  ≤  S  and  S − L  ≤  1 ms + 30·L/N,

i.e. no record lies after the stop (1 ms for the tag's rounding), and the silence after the
last record is shorter than 30 mean inter-event intervals (``N`` events; a Poisson source is
silent that long with probability e⁻³⁰).  A file of no events at all has no rate to bound the
silence by: any header time at or after the record end (its overflows' time) is consistent,
so a dark measurement keeps the time it ran (a stream without photons, dc = 0).

The exposure is ``TTResult_StopAfter`` when consistent, else ``MeasDesc_AcquisitionTime``
when consistent, else the record end; it always covers the last photon.  Every disagreement
is logged as a warning: a stop tag that contradicts the records, and a measurement that was
stopped before its set time.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any, TypeGuard

log = logging.getLogger(__name__)

__all__ = ["MeasuredExposure", "measured_exposure"]

STOP_TAG = "TTResult_StopAfter"
SET_TAG = "MeasDesc_AcquisitionTime"
LAST_RECORD = "last record"
_ROUNDING = Fraction(1, 1000)  # the tags count whole milliseconds
_GAP_INTERVALS = 30


@dataclass(frozen=True)
class MeasuredExposure:
    """The exposure chosen for a file.

    Attributes
    ----------
    ticks : int
        Exposure in ticks (> last photon tick).
    source : str
        ``"TTResult_StopAfter"``, ``"MeasDesc_AcquisitionTime"`` or ``"last record"``.
    record_end_ticks : int
        The record end L in ticks.
    """

    ticks: int
    source: str
    record_end_ticks: int


def _ms(value: Any) -> Fraction | None:
    """A header time in ms as exact seconds; None unless a positive number (``value`` is the
    raw tag, of whatever type the file gave it)."""
    if isinstance(value, (bool, str)):
        return None  # a damaged tag type, not a time
    try:
        v = Fraction(value) / 1000 if value is not None else None
    except (TypeError, ValueError, OverflowError):
        return None
    return v if v is not None and v > 0 else None


def _fmt(x: Fraction) -> str:
    return f"{float(x):.6g} s"


def measured_exposure(
    path: Path | str,
    *,
    resolution: Fraction,
    record_end_ticks: int,
    last_photon_tick: int | None,
    n_events: int,
    stop_after_ms: object = None,
    acquisition_ms: object = None,
) -> MeasuredExposure:
    """Choose a file's exposure from its header times and its records (module docstring).

    Parameters
    ----------
    path : Path or str
        The file, for the warnings.
    resolution : Fraction
        Tick length Q in seconds.
    record_end_ticks : int
        The record end L in ticks.
    last_photon_tick : int or None
        The last photon's tick (None: no photons); the exposure covers it.
    n_events : int
        Photons and markers in the file (for the silence allowance).
    stop_after_ms, acquisition_ms : int or float, optional
        ``TTResult_StopAfter`` and ``MeasDesc_AcquisitionTime`` in ms (absent or ≤ 0: not
        recorded).
    """
    q = Fraction(resolution)
    end = Fraction(record_end_ticks) * q
    slack_after = _ROUNDING + (_GAP_INTERVALS * end / n_events if n_events else end)
    stop, setting = _ms(stop_after_ms), _ms(acquisition_ms)

    def consistent(s: Fraction | None) -> TypeGuard[Fraction]:
        if s is None or s < end - _ROUNDING:
            return False
        return n_events == 0 or s - end <= slack_after

    if consistent(stop):
        seconds, source = stop, STOP_TAG
    elif consistent(setting):
        seconds, source = setting, SET_TAG
    else:
        seconds, source = end, LAST_RECORD
    _warn_disagreements(
        path, end, seconds, source, (stop_after_ms, stop), (acquisition_ms, setting)
    )
    ticks = math.ceil(seconds / q)
    if last_photon_tick is not None:
        ticks = max(ticks, int(last_photon_tick) + 1)
    return MeasuredExposure(int(ticks), source, int(record_end_ticks))


def _warn_disagreements(
    path: Path | str,
    end: Fraction,
    seconds: Fraction,
    source: str,
    stop_pair: tuple[object, Fraction | None],
    set_pair: tuple[object, Fraction | None],
) -> None:
    """The warnings of :func:`measured_exposure`: a header time that disagrees with the
    records, a measurement stopped before its setting, a header time that is no positive
    time in ms.  ``stop_pair``, ``set_pair``: ``(raw, parsed)`` of ``TTResult_StopAfter``
    and ``MeasDesc_AcquisitionTime``."""
    (stop_after_ms, stop), (acquisition_ms, setting) = stop_pair, set_pair
    if stop is not None and source != STOP_TAG:
        log.warning(
            "%s: %s = %s disagrees with the records (last record at %s); exposure %s from %s",
            path,
            STOP_TAG,
            _fmt(stop),
            _fmt(end),
            _fmt(seconds),
            source,
        )
    elif stop is None and source == LAST_RECORD:
        log.warning(
            "%s: no usable %s%s; exposure %s from the last record",
            path,
            STOP_TAG,
            f" and {SET_TAG} = {_fmt(setting)} disagrees with it" if setting else "",
            _fmt(end),
        )
    if (
        setting is not None
        and stop is not None  # source is STOP_TAG only with it
        and source == STOP_TAG
        and abs(setting - stop) > _ROUNDING
    ):
        log.warning(
            "%s: measurement set to %s (%s) stopped after %s (%s, last record at %s); exposure %s",
            path,
            _fmt(setting),
            SET_TAG,
            _fmt(stop),
            STOP_TAG,
            _fmt(end),
            _fmt(seconds),
        )
    for tag, raw, parsed in ((STOP_TAG, stop_after_ms, stop), (SET_TAG, acquisition_ms, setting)):
        if raw is not None and parsed is None and not (tag == STOP_TAG and source == LAST_RECORD):
            log.warning(
                "%s: %s = %r is not a positive time in ms; ignored (exposure %s from %s)",
                path,
                tag,
                raw,
                _fmt(seconds),
                source,
            )
