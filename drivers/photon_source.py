"""Photon sources that feed the simulated TDC.

A :class:`PhotonSource` answers one question: which photons arrive in the tick interval
``[start_tick, stop_tick)``?  The simulated PicoHarp (:mod:`drivers.sim_usb`) asks it for
consecutive intervals as its clock advances.  Answers must not depend on how the time
axis is chopped into intervals, so that a stream read in any chunking is the same stream.

Two built-in sources: :class:`PoissonSource` (homogeneous Poisson arrivals, reproducible
from a seed) and :class:`ArraySource` (replays a given stream).  A scene-driven source from
the simulated lab implements the same protocol; its :meth:`PhotonSource.set_position` hook
is called with the galvo angles so that the scanned point selects the flux.
"""

from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

import numpy as np

from fluxprobe.errors import InputError

__all__ = ["PhotonSource", "PoissonSource", "ArraySource"]


@runtime_checkable
class PhotonSource(Protocol):
    """What the simulated TDC needs from a light source.

    Attributes
    ----------
    resolution_s : float
        Length of one tick in seconds (the TDC's base resolution).
    """

    resolution_s: float

    def photons(self, start_tick: int, stop_tick: int) -> tuple[np.ndarray, np.ndarray]:
        """Photons arriving in ``[start_tick, stop_tick)``.

        Returns
        -------
        ticks : int64[N]
            Absolute arrival times, sorted ascending.
        channels : uint8[N]
            TDC input channel of each photon (0..4).
        """
        ...

    def set_position(self, x_deg: float, y_deg: float) -> None:
        """Point the source at galvo angles ``(x_deg, y_deg)``; default: no effect."""
        return None


_EMPTY = (np.empty(0, np.int64), np.empty(0, np.uint8))


class PoissonSource(PhotonSource):
    """Homogeneous Poisson arrivals on one channel.

    The time axis is cut into fixed blocks of ``2^k`` ticks; each block's photons are drawn
    from a generator seeded with ``(seed, block index)``, so any interval is reproducible
    regardless of how the axis was queried before.

    Parameters
    ----------
    rate_cps : float
        Mean photon rate in counts per second (≥ 0).
    resolution_s : float
        Tick length in seconds (4 ps for a PicoHarp 300).
    seed : int
        Seed of the stream.
    channel : int
        TDC input channel the photons arrive on (default 1, the PicoHarp's detector input).
    """

    def __init__(
        self, rate_cps: float, resolution_s: float = 4e-12, seed: int = 0, channel: int = 1
    ) -> None:
        if not (math.isfinite(rate_cps) and rate_cps >= 0):
            raise InputError(f"rate_cps must be finite and >= 0, got {rate_cps!r}")
        if not (math.isfinite(resolution_s) and resolution_s > 0):
            raise InputError(f"resolution_s must be finite and > 0, got {resolution_s!r}")
        if not 0 <= channel <= 4:
            raise InputError(f"channel must be 0..4, got {channel}")
        self.rate_cps = float(rate_cps)
        self.resolution_s = float(resolution_s)
        self.seed = int(seed)
        self.channel = int(channel)
        per_tick = self.rate_cps * self.resolution_s
        target = 65536.0  # photons per block
        k = 40 if per_tick == 0 else round(math.log2(target / per_tick))
        self.block_ticks = 1 << min(max(k, 10), 50)
        self._mean_per_block = per_tick * self.block_ticks
        self._cache: dict[int, np.ndarray] = {}

    def _block(self, index: int) -> np.ndarray:
        hit = self._cache.get(index)
        if hit is not None:
            return hit
        rng = np.random.default_rng([self.seed, index])
        n = int(rng.poisson(self._mean_per_block))
        lo = index * self.block_ticks
        ticks = np.sort(rng.integers(lo, lo + self.block_ticks, size=n, dtype=np.int64))
        if len(self._cache) >= 4:
            self._cache.pop(next(iter(self._cache)))
        self._cache[index] = ticks
        return ticks

    def photons(self, start_tick: int, stop_tick: int) -> tuple[np.ndarray, np.ndarray]:
        if stop_tick <= start_tick or self.rate_cps == 0:
            return _EMPTY
        first = start_tick // self.block_ticks
        last = (stop_tick - 1) // self.block_ticks
        parts = [self._block(b) for b in range(first, last + 1)]
        ticks = parts[0] if len(parts) == 1 else np.concatenate(parts)
        lo = np.searchsorted(ticks, start_tick, side="left")
        hi = np.searchsorted(ticks, stop_tick, side="left")
        ticks = ticks[lo:hi]
        return ticks, np.full(ticks.size, self.channel, dtype=np.uint8)


class ArraySource(PhotonSource):
    """Replays a fixed stream.

    Parameters
    ----------
    ticks : int64[N]
        Absolute arrival times, sorted ascending, non-negative.
    channels : uint8[N] or int, optional
        Channel per photon, or one channel for all (default 1).
    resolution_s : float
        Tick length in seconds.
    """

    def __init__(
        self,
        ticks: np.ndarray,
        channels: np.ndarray | int = 1,
        resolution_s: float = 4e-12,
    ) -> None:
        t = np.asarray(ticks)
        if t.ndim != 1 or (t.size and t.dtype.kind not in "iu"):
            raise InputError("ArraySource: ticks must be a 1-D integer array")
        t = t.astype(np.int64)
        if t.size and (t[0] < 0 or np.any(np.diff(t) < 0)):
            raise InputError("ArraySource: ticks must be non-negative and sorted ascending")
        c = np.asarray(channels)
        c = np.full(t.size, int(c), np.uint8) if c.ndim == 0 else c.astype(np.uint8)
        if c.shape != t.shape:
            raise InputError(f"ArraySource: {c.size} channels for {t.size} ticks")
        if c.size and c.max() > 4:
            raise InputError("ArraySource: channels must be 0..4")
        if not (math.isfinite(resolution_s) and resolution_s > 0):
            raise InputError(f"resolution_s must be finite and > 0, got {resolution_s!r}")
        self.ticks = t
        self.channels = c
        self.resolution_s = float(resolution_s)

    def photons(self, start_tick: int, stop_tick: int) -> tuple[np.ndarray, np.ndarray]:
        lo = np.searchsorted(self.ticks, start_tick, side="left")
        hi = np.searchsorted(self.ticks, max(stop_tick, start_tick), side="left")
        return self.ticks[lo:hi], self.channels[lo:hi]
