"""Timestamp streams: int64 ticks, the tick length and the exposure.

A :class:`Stream` is what every probing engine consumes.  It is validated once, at
construction: 1-D, integer dtype, non-negative, sorted ascending, all ticks inside the
exposure.  Errors name the problem and the index of the first offending element.  A stream
without timestamps is a measurement only when its exposure is given (a dark measurement of
known length: dc = 0); without an exposure it is refused.  The probing engines need photons
(:meth:`Stream.require_photons`); :func:`probing.pipeline.run_probe` answers an empty stream
itself (dc = 0, no components, a warning).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np

from fluxprobe.errors import StreamError

from .phase import exact_resolution, parse_exact

__all__ = ["Stream", "validate_ticks"]


def validate_ticks(ticks: object, *, name: str = "stream", allow_empty: bool = False) -> np.ndarray:
    """Check a tick array and return it as a contiguous int64 array.

    ``allow_empty``: an empty array (of any integer or float dtype: it holds no value to
    check) is returned as int64[0] instead of refused.

    Raises
    ------
    StreamError
        One line naming the problem and, where it applies, the first bad index.
    """
    arr = np.asarray(ticks)
    if arr.ndim != 1:
        raise StreamError(f"{name}: ticks must be a 1-D array, got shape {arr.shape}")
    if arr.size == 0:
        if allow_empty and arr.dtype.kind in "iuf":
            return np.zeros(0, np.int64)
        raise StreamError(
            f"{name}: stream is empty (no timestamps); give its exposure to probe a "
            "measurement without photons (dc = 0)"
        )
    if arr.dtype.kind not in "iu":
        raise StreamError(f"{name}: ticks must be integers, got dtype {arr.dtype}")
    if arr.dtype.kind == "u" and arr.dtype.itemsize == 8:
        big = np.flatnonzero(arr > np.iinfo(np.int64).max)
        if big.size:
            raise StreamError(f"{name}: tick at index {big[0]} exceeds the int64 range")
    arr = np.ascontiguousarray(arr, dtype=np.int64)
    neg = np.flatnonzero(arr < 0)
    if neg.size:
        i = int(neg[0])
        raise StreamError(f"{name}: negative tick {arr[i]} at index {i}")
    dec = np.flatnonzero(np.diff(arr) < 0)
    if dec.size:
        i = int(dec[0]) + 1
        raise StreamError(
            f"{name}: ticks not sorted ascending: tick {arr[i]} at index {i} follows {arr[i - 1]}"
        )
    return arr


@dataclass(frozen=True)
class Stream:
    """A validated photon timestamp stream.

    Parameters
    ----------
    ticks : int64[M]
        Detection times in ticks from the start of the exposure, sorted ascending; M = 0
        only with ``exposure_s`` (a measurement of known length without photons).
    resolution_s : float or Fraction
        Tick length Q in seconds (read exactly, see :func:`probing.phase.exact_resolution`).
    exposure_s : float, Fraction or str, optional
        Exposure W in seconds; defaults to ``(last tick + 1)·Q``.  Every tick must satisfy
        ``tick·Q < W``.  A float is read as its shortest decimal, a Fraction or decimal
        string exactly; the exposure in ticks is ``ceil(W/Q)``.
    channels : uint8[M], optional
        Detector channel of each timestamp.
    exposure_source : str, optional
        Where the exposure came from (``"TTResult_StopAfter"``, ``"last record"``,
        ``"--exposure"``, ...), recorded in results; default ``"last record"`` when
        ``exposure_s`` is not given, else None (unknown).
    """

    ticks: np.ndarray
    resolution_s: float
    exposure_s: float = 0.0
    channels: np.ndarray | None = None
    resolution: Fraction = field(init=False, repr=False)
    exposure_ticks: int = field(init=False, repr=False)
    exposure_source: str | None = field(default=None, repr=False)

    def __init__(
        self, ticks, resolution_s, exposure_s=None, channels=None, *, exposure_source=None
    ):
        arr = validate_ticks(ticks, allow_empty=exposure_s is not None)
        q = exact_resolution(resolution_s)
        last = int(arr[-1]) if arr.size else -1
        if exposure_s is None:
            n_exp = last + 1
            exposure_source = exposure_source or "last record"
        else:
            if isinstance(exposure_s, (Fraction, str)):
                w_exact = parse_exact(exposure_s, name="exposure")
                ok = w_exact > 0
            else:
                e = float(exposure_s)
                ok = math.isfinite(e) and e > 0
                w_exact = Fraction(repr(e)) if ok else Fraction(0)
            if not ok:
                raise StreamError(
                    f"exposure must be a positive number of seconds, got {exposure_s!r}"
                )
            # Exposure in ticks: ceil(W/Q) computed exactly from the decimal value of W.
            n_exp = math.ceil(w_exact / q)
            if last >= n_exp:
                bad = int(np.searchsorted(arr, n_exp))
                raise StreamError(
                    f"stream: tick {arr[bad]} at index {bad} lies beyond the exposure "
                    f"of {float(w_exact)!r} s ({n_exp} ticks)"
                )
        if channels is not None:
            ch = np.asarray(channels)
            if ch.shape != arr.shape:
                raise StreamError(
                    f"stream: channels has shape {ch.shape}, ticks has shape {arr.shape}"
                )
            if ch.dtype.kind not in "iu":
                raise StreamError(f"stream: channels must be integers, got dtype {ch.dtype}")
            ch = np.ascontiguousarray(ch, dtype=np.int16)
        else:
            ch = None
        object.__setattr__(self, "ticks", arr)
        object.__setattr__(self, "resolution", q)
        object.__setattr__(self, "resolution_s", float(q))
        object.__setattr__(self, "exposure_ticks", int(n_exp))
        object.__setattr__(self, "exposure_s", float(n_exp * q))
        object.__setattr__(self, "channels", ch)
        object.__setattr__(self, "exposure_source", exposure_source)

    # ------------------------------------------------------------------ properties
    def __len__(self) -> int:
        return int(self.ticks.size)

    @property
    def n(self) -> int:
        """Number of timestamps M."""
        return int(self.ticks.size)

    def require_photons(self, what: str = "probing") -> None:
        """Raise :class:`StreamError` when the stream holds no timestamps: ``what`` needs
        photons (the probing pipeline answers an empty stream with dc = 0 instead)."""
        if self.ticks.size == 0:
            raise StreamError(
                f"stream: no timestamps in {self.exposure_s:g} s: {what} needs photons "
                "(dc = 0; probing.pipeline.run_probe answers such a stream)"
            )

    @property
    def nyquist_hz(self) -> float:
        """Highest recoverable frequency 1/(2Q) in Hz (Proposition 2)."""
        return float(1 / (2 * self.resolution))

    @property
    def exposure(self) -> Fraction:
        """Exposure W = exposure_ticks·Q in seconds, exact."""
        return self.exposure_ticks * self.resolution

    def channels_present(self) -> list[int] | None:
        """Sorted distinct channel numbers of the timestamps, or None without channels."""
        if self.channels is None:
            return None
        return [int(c) for c in np.unique(self.channels)]

    @property
    def mean_rate(self) -> float:
        """Mean detected flux N/W in photons per second."""
        return self.n / self.exposure_s

    def seconds(self) -> np.ndarray:
        """Timestamps in seconds (float64) — for display and short spans only."""
        return self.ticks * self.resolution_s

    # ------------------------------------------------------------------ derived streams
    def window(self, window_s: float) -> Stream:
        """The leading part of the stream: timestamps in [0, window_s), exposure window_s.

        Raises
        ------
        StreamError
            If the window is not positive, exceeds the exposure, or holds no timestamp.
        """
        w = float(window_s)
        if not math.isfinite(w) or w <= 0:
            raise StreamError(f"window must be a positive number of seconds, got {w!r}")
        n_w = math.ceil(Fraction(repr(w)) / self.resolution)
        if n_w > self.exposure_ticks:
            raise StreamError(f"window of {w!r} s exceeds the exposure of {self.exposure_s!r} s")
        if n_w == self.exposure_ticks:
            return self
        m = int(np.searchsorted(self.ticks, n_w, side="left"))
        if m == 0:
            raise StreamError(f"window of {w!r} s holds no timestamp")
        ch = None if self.channels is None else self.channels[:m]
        return Stream(
            self.ticks[:m], self.resolution, n_w * self.resolution, ch, exposure_source="window"
        )

    def thin(self, p: float, seed: int | np.random.Generator | None = None) -> Stream:
        """Bernoulli thinning: keep each timestamp independently with probability p."""
        p = float(p)
        if not 0.0 < p <= 1.0:
            raise StreamError(f"thinning probability must be in (0, 1], got {p!r}")
        rng = np.random.default_rng(seed)
        keep = rng.random(self.n) < p
        if not keep.any():
            raise StreamError("thinning removed every timestamp")
        ch = None if self.channels is None else self.channels[keep]
        return Stream(
            self.ticks[keep],
            self.resolution,
            self.exposure,
            ch,
            exposure_source=self.exposure_source,
        )

    def select_channel(self, channel: int) -> Stream:
        """Only the timestamps of one detector channel."""
        if self.channels is None:
            raise StreamError("stream has no channel information")
        keep = self.channels == int(channel)
        if not keep.any():
            present = sorted(set(np.unique(self.channels).tolist()))
            raise StreamError(f"no timestamps on channel {channel}; channels present: {present}")
        return Stream(
            self.ticks[keep],
            self.resolution,
            self.exposure,
            self.channels[keep],
            exposure_source=self.exposure_source,
        )
