"""Temporal pixel alignment (seed E.3.1): every pixel's flux on one common absolute timeline.

A galvo scan acquires its pixels one after the other, each from its own start, so pixel
``p``'s flux ``φ_p(t)`` (t from its tick 0) is shifted against every other pixel's by an
unknown lab time.  The seed aligns them with two signals recorded with the photons:

* the laser **sync**, which fixes each pixel's phase *within the laser period*;
* a slow **marker** (the fan blades interrupting a DC laser beam, the mains phase), which
  fixes the correspondence *pulse to pulse*: "a pixel's pulse 0 is the pulse closest to
  the time instant when the fan interrupts the DC laser beam".

Here the common time origin of pixel ``p`` is the tick (in that pixel's own ticks)
``origin_p`` of its pulse 0: the sync edge closest to its first marker.  Common time is
``T = (τ − origin_p)·Q``; all pixels then see the laser at the same phase and the slow
process at the same phase within one laser period (50 ns of a 9 ms blade period).  Without
a marker the pulse-to-pulse correspondence is unknown (origin: the sync edge closest to the
pixel's start, aligned within the period only); without a sync the marker alone is used
(origin: the marker tick, the laser phase unaligned).  :class:`Alignment` says which.

A TDC with a free-running clock (:attr:`drivers.tdc.Tdc.start_tick`) gives a third way,
exact in ticks and needing no marker: each pixel's start ``s_p`` on that clock puts every
pixel on one device timeline.  Pulse 0 is then the pulse closest to one device instant
``R`` (default pixel 0's start): ``origin_p`` is the sync edge closest to ``R − s_p`` (own
ticks), or ``R − s_p`` itself without a sync (method ``"sync+device-clock"`` /
``"device-clock"``).  Markers, where a pixel has them, still win: they tie the pixels to
the scene's own slow process, whereas the device clock ties them to absolute time, so
rendering common time ``T`` evaluates pixel ``p``'s series ``|T − (s_p − R)·Q|`` away from its
data: exact for the simulated lab, but a line known only to ``δf`` turns by ``2π·δf`` per
second of that distance.

Inputs are plain arrays (no store API): per-pixel sync and marker ticks in the pixel's own
ticks, each pixel's start on a common device clock, or a sync phase-locked to that clock.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np
import numpy.typing as npt

from fluxprobe.errors import InputError

from ..phase import exact_resolution

__all__ = ["Alignment", "align_pixels"]


@dataclass(frozen=True)
class Alignment:
    """How the pixels were put on the common timeline.

    Attributes
    ----------
    origins : int64[P]
        Tick of common time 0 in each pixel's own ticks (may lie outside the dwell).
    within_period : bool[P]
        The laser phase is aligned (from a sync).
    pulse_to_pulse : bool[P]
        The pulse correspondence is aligned (from a marker).
    anchors : int64[P]
        The marker tick used (pixel ticks), −1 where none.
    method : str
        ``"sync+marker"``, ``"sync"``, ``"marker"`` or ``"none"`` (what all pixels had).
    sync_period_s : float or None
    marker_mask : int or None
    notes : list of str
    reference_tick : int or None
        Device-clock tick of pulse 0's anchor where the device clock was used.
    """

    origins: np.ndarray
    within_period: np.ndarray
    pulse_to_pulse: np.ndarray
    anchors: np.ndarray
    method: str
    sync_period_s: float | None
    marker_mask: int | None
    notes: list[str] = field(default_factory=list)
    reference_tick: int | None = None

    @classmethod
    def none(
        cls, n_pixels: int, note: str = "no sync and no marker: pixels not aligned"
    ) -> Alignment:
        z = np.zeros(n_pixels, bool)
        return cls(
            np.zeros(n_pixels, np.int64), z, z.copy(), np.full(n_pixels, -1, np.int64),
            "none", None, None, [note],
        )  # fmt: skip

    def to_attrs(self) -> dict:
        """JSON summary for a store's attributes (per-pixel arrays are stored separately)."""
        return {
            "method": self.method,
            "origin": {
                "sync+marker": "pulse 0: the sync edge closest to the pixel's first marker",
                "sync+device-clock": "pulse 0: the sync edge closest to one device-clock "
                "instant (the reference tick)",
                "device-clock": "one device-clock instant (the reference tick)",
                "sync": "the sync edge closest to the pixel's start",
                "marker": "the pixel's first marker",
                "none": "the pixel's first tick",
            }.get(self.method, self.method),
            "reference_tick": self.reference_tick,
            "sync_period_s": self.sync_period_s,
            "marker_mask": self.marker_mask,
            "pixels_within_period": int(self.within_period.sum()),
            "pixels_pulse_to_pulse": int(self.pulse_to_pulse.sum()),
            "n_pixels": int(self.origins.size),
            "notes": list(self.notes),
        }


def _sync_period_ticks(
    sync_hz: float | str | None, sync_ticks: Iterable[npt.ArrayLike] | None, q: Fraction
) -> Fraction | None:
    if sync_hz is not None:
        f = exact_resolution(sync_hz, name="sync frequency")
        return 1 / (f * q)
    if sync_ticks is None:
        return None
    best = None
    for s in sync_ticks:
        s = np.asarray(s, np.int64)
        if s.size >= 2:
            span = int(s[-1] - s[0])
            if best is None or span > best[0]:
                med = float(np.median(np.diff(s)))
                best = (span, round(span / med) if med > 0 else 0)
    if best is None or best[1] <= 0:
        return None
    return Fraction(best[0], best[1])


def align_pixels(
    n_pixels: int,
    resolution_s: float | Fraction | str,
    *,
    sync_hz: float | str | None = None,
    sync_ticks: Iterable[npt.ArrayLike] | None = None,
    start_ticks: npt.ArrayLike | None = None,
    reference_tick: int | None = None,
    sync_ref_tick: int | None = None,
    marker_ticks: Iterable[npt.ArrayLike] | None = None,
    marker_bits: Iterable[npt.ArrayLike] | None = None,
    marker_mask: int = 1,
) -> Alignment:
    """Common-time origins of every pixel (see the module docstring).

    Parameters
    ----------
    n_pixels : int
    resolution_s : float, Fraction or str
        Tick Q (s).
    sync_hz : float, optional
        Sync (laser) frequency (Hz, read as its shortest decimal); default: the period
        measured from ``sync_ticks``.
    sync_ticks : sequence of int64[S_p], optional
        Sync edges of each pixel in its own ticks.
    start_ticks : int64[P], optional
        Each pixel's tick 0 on one free-running device clock (exact ticks): pixels without
        a marker anchor pulse 0 at device tick ``reference_tick``; with ``sync_ref_tick``
        (a sync edge on that clock) and ``sync_hz`` it also gives the sync phase of pixels
        without sync records (a sync phase-locked to the device clock).
    reference_tick : int, optional
        Device tick of common time 0's anchor (default ``start_ticks[0]``).
    marker_ticks, marker_bits : sequences of int64[M_p], uint8[M_p], optional
        Each pixel's marker events (own ticks) and their bits.
    marker_mask : int
        Markers whose bits share this mask are used (1: "beam interrupted" in the fan lab).

    Returns
    -------
    Alignment
    """
    n = int(n_pixels)
    if n < 0:
        raise InputError("n_pixels must be ≥ 0")
    q = exact_resolution(resolution_s)

    def per_pixel(seq: Iterable[npt.ArrayLike] | None, name: str) -> list[np.ndarray] | None:
        if seq is None:
            return None
        seq = list(seq)
        if len(seq) != n:
            raise InputError(f"{name} has {len(seq)} entries for {n} pixels")
        return [np.asarray(s, np.int64).ravel() for s in seq]

    sync = per_pixel(sync_ticks, "sync_ticks")
    marks = per_pixel(marker_ticks, "marker_ticks")
    bits = per_pixel(marker_bits, "marker_bits")
    if marks is not None and bits is not None:
        for p in range(n):
            if bits[p].size != marks[p].size:
                raise InputError(f"pixel {p}: {marks[p].size} marker ticks, {bits[p].size} bits")
    starts = None
    ref = None
    if start_ticks is not None:
        starts = np.asarray(start_ticks, np.int64).ravel()
        if starts.size != n:
            raise InputError(f"start_ticks has {starts.size} entries for {n} pixels")
        if n:
            ref = int(starts[0]) if reference_tick is None else int(reference_tick)
    period = _sync_period_ticks(sync_hz, sync, q)
    notes: list[str] = []
    origins = np.zeros(n, np.int64)
    in_period = np.zeros(n, bool)
    p2p = np.zeros(n, bool)
    by_clock = np.zeros(n, bool)  # pulse 0 from the device clock
    by_sync = np.zeros(n, bool)
    anchors = np.full(n, -1, np.int64)
    for p in range(n):
        anchor = 0
        if marks is not None and marks[p].size:
            use = marks[p] if bits is None else marks[p][(bits[p] & marker_mask) != 0]
            if use.size:
                anchor = int(use.min())
                anchors[p] = anchor
                p2p[p] = True
        if not p2p[p] and ref is not None and starts is not None:  # ref comes from starts
            anchor = ref - int(starts[p])  # the reference instant in this pixel's ticks
            p2p[p] = by_clock[p] = True
        edge = None  # one sync edge of this pixel (Fraction ticks)
        if period is not None and sync is not None and sync[p].size:
            s = sync[p]
            edge = Fraction(int(s[int(np.argmin(np.abs(s - anchor)))]))
        elif period is not None and starts is not None and sync_ref_tick is not None:
            edge = Fraction(int(sync_ref_tick) - int(starts[p]))
        if edge is not None and period is not None:  # an edge needs the period
            k = round((anchor - edge) / period)
            origins[p] = math.floor(edge + k * period + Fraction(1, 2))
            in_period[p] = by_sync[p] = True
        else:
            origins[p] = anchor
            in_period[p] = by_clock[p]  # one clock for all: the laser phase too (see below)
    if n and by_clock.any() and not by_sync[by_clock].all():
        notes.append(
            "laser phase from the device clock alone: aligned as far as the light source "
            "keeps time with the TDC's clock (exact in the simulated lab)"
        )
    if n and not in_period.any():
        notes.append("no sync: the laser phase of the pixels is not aligned")
    elif not in_period.all():
        notes.append(f"{int((~in_period).sum())} pixel(s) without sync: phase not aligned")
    if n and not p2p.any():
        notes.append("no marker: pulse-to-pulse correspondence unknown (aligned within a period)")
    elif not p2p.all():
        notes.append(f"{int((~p2p).sum())} pixel(s) without a marker: pulse 0 unknown")
    if n and by_clock.all():
        method = "sync+device-clock" if by_sync.all() else "device-clock"
    elif n and by_clock.any() and in_period.all() and p2p.all():
        method = "partial"
        notes.append(f"{int(by_clock.sum())} pixel(s) without a marker: pulse 0 from the clock")
    elif in_period.all() and p2p.all():
        method = "sync+marker"
    elif in_period.all():
        method = "sync"
    elif p2p.all():
        method = "marker"
    elif not in_period.any() and not p2p.any():
        method = "none"
    else:
        method = "partial"
    return Alignment(
        origins,
        in_period,
        p2p,
        anchors,
        method,
        None if period is None else float(period * q),
        int(marker_mask) if marks is not None else None,
        notes,
        ref if by_clock.any() else None,
    )
