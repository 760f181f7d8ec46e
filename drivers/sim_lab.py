"""The simulated lab behind the simulated TDC: photons depend on where the galvos point.

:class:`LabPhotonSource` is a :class:`~drivers.photon_source.PhotonSource` driven by a
:class:`probing.simulate.lab.LabScene`.  ``set_position(x_deg, y_deg)`` (called by the
simulated galvo controller once a move has settled) selects the scene the pixel sees;
``photons(start_tick, stop_tick)`` returns its detected photons::

    source = LabPhotonSource(lab_scene("fan"))
    tdc = connect_tdc({"kind": "simulated", "paced": False}, source=source)
    galvo = connect_galvo(listener=source.set_position)

Determinism.  Each position's time axis is cut into fixed segments of ``2^k`` ticks; the
stream is generated segment after segment by :class:`probing.simulate.StreamGenerator`
with a seed derived from ``(lab seed, position)`` and the segment index, dead time and
afterpulses carried across segment boundaries.  The answer for an interval therefore does
not depend on how the time axis was chunked by earlier queries.

Lab time.  A pixel's tick 0 is a lab time derived from its position (``start_phase=
"random"``, default: as if the pixels had been acquired at unrelated moments, which is why
the seed aligns pixels with marker events) or lab time 0 for every pixel (``"aligned"``:
as if every acquisition were triggered by the same marker).  ``"continuous"`` is one
measurement across positions (a marker-timed scan): device tick τ is lab time τ·Q at
every position, and a position's photons start, with a fresh detector state, at the
first tick asked for after the galvo arrived there (so a new position costs no replay of
the time before it).  :meth:`markers` gives the
lab's marker events (chopped beam, mains phase) on the same tick axis.
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from fractions import Fraction

import numpy as np

from fluxprobe.errors import InputError
from fluxprobe.probing.phase import exact_resolution
from fluxprobe.probing.simulate.generate import StreamGenerator
from fluxprobe.probing.simulate.lab import LabScene

from .photon_source import PhotonSource

__all__ = ["LabPhotonSource"]

_TARGET_PHOTONS = 8192.0  # expected photons per segment
_MAX_SEGMENT_LOG2 = 31  # at most 2^31 ticks (8.6 ms at 4 ps): short dwells stay cheap


class _PixelStream:
    def __init__(
        self, lab: LabScene, x: float, y: float, q: Fraction, start_phase: str, entry: int = 0
    ) -> None:
        self.q = q
        kx, ky = (int(round(v * 1e6)) + (1 << 40) for v in (x, y))
        f = getattr(lab, "filter", "none")  # a filter scan is a new acquisition: new noise
        extra = [] if f == "none" else [1 + ("red", "green", "blue").index(f)]
        if start_phase == "continuous":
            extra.append(entry)  # every visit of a position is new light on the detector
        ss = np.random.SeedSequence([lab.seed, kx, ky, *extra])
        seed_word, origin_word = (int(w) for w in ss.generate_state(2, np.uint64))
        per_s = 1 / q
        if start_phase == "random":
            self.origin = Fraction(origin_word % int(per_s)) * q
        else:  # "aligned": lab time 0; "continuous": the lab time the galvo arrived at
            self.origin = Fraction(entry) * q
        scene = lab.pixel_scene(x, y)
        gen = StreamGenerator(scene, seed=seed_word, origin_s=self.origin, segment_ticks=1)
        rate = max(gen.rate_bound_cps, 1.0)
        k = round(math.log2(_TARGET_PHOTONS / (rate * float(q))))
        gen.segment_ticks = 1 << min(max(k, 10), _MAX_SEGMENT_LOG2)
        # jitter (and rounding) can move a tick this far past its segment's range
        self.margin = 2 + math.ceil(10 * scene.jitter_sigma_s / float(q))
        self.gen = gen
        self.lab = lab
        self._cache: OrderedDict[int, np.ndarray] = OrderedDict()

    def _segment(self, k: int) -> np.ndarray:
        hit = self._cache.get(k)
        if hit is not None:
            self._cache.move_to_end(k)
            return hit
        ticks = self.gen.segment(k)
        self._cache[k] = ticks
        while len(self._cache) > 6:
            self._cache.popitem(last=False)
        return ticks

    def ticks(self, a: int, b: int) -> np.ndarray:
        s, m = self.gen.segment_ticks, self.margin
        k0, k1 = a // s, (b - 1) // s
        if a - k0 * s < m:
            k0 = max(0, k0 - 1)
        if (k1 + 1) * s - b < m:
            k1 += 1
        parts = [self._segment(k) for k in range(k0, k1 + 1)]
        t = np.concatenate(parts)
        t = t[(t >= a) & (t < b)]
        if t.size > 1 and np.any(np.diff(t) < 0):  # jitter across a segment boundary
            t.sort(kind="stable")
        return t

    def markers(self, a: int, b: int) -> tuple[np.ndarray, np.ndarray]:
        rel, bits = self.lab.markers(self.origin + a * self.q, self.origin + b * self.q)
        ticks = a + np.floor(rel / float(self.q) + 0.5).astype(np.int64)
        keep = (ticks >= a) & (ticks < b)
        return ticks[keep], bits[keep]


class LabPhotonSource(PhotonSource):
    """Photons of a spatial lab scene at the current galvo position.

    Parameters
    ----------
    lab : LabScene
        What the pixel sees where (:func:`probing.simulate.lab.lab_scene`).
    channel : int
        TDC input the SPAD is wired to (default 1).
    start_phase : {"random", "aligned"}
        Lab time of each pixel's tick 0 (see the module docstring).
    position : (float, float)
        Initial galvo position in degrees.

    Thread safety: ``set_position`` may be called from the galvo thread while the TDC
    thread calls ``photons``.
    """

    def __init__(
        self,
        lab: LabScene,
        *,
        channel: int = 1,
        start_phase: str = "random",
        position: tuple[float, float] = (0.0, 0.0),
    ) -> None:
        if not isinstance(lab, LabScene):
            raise InputError("LabPhotonSource needs a probing.simulate.lab.LabScene")
        if not 0 <= channel <= 4:
            raise InputError(f"channel must be 0..4, got {channel}")
        if start_phase not in ("random", "aligned", "continuous"):
            raise InputError(
                f"start_phase must be 'random', 'aligned' or 'continuous', got {start_phase!r}"
            )
        self.lab = lab
        self.resolution_s = float(lab.resolution_s)
        self._q = exact_resolution(lab.resolution_s)
        self.channel = int(channel)
        self.start_phase = start_phase
        self._lock = threading.Lock()
        self._position = (float(position[0]), float(position[1]))
        self._streams: OrderedDict[tuple[float, float, str], _PixelStream] = OrderedDict()
        self.moves = 0
        self._entry: int | None = None
        self._current: _PixelStream | None = None
        #: marker lines the scene drives (bit i: TDC marker input M(i+1)); an input that
        #: carries another cable (a scan controller's markers) is masked off
        self.marker_mask = 0xF

    @property
    def position(self) -> tuple[float, float]:
        """Galvo position (degrees) the source currently renders."""
        with self._lock:
            return self._position

    def set_position(self, x_deg: float, y_deg: float) -> None:
        x, y = float(x_deg), float(y_deg)
        if not (math.isfinite(x) and math.isfinite(y)):
            raise InputError(f"position must be finite, got ({x_deg!r}, {y_deg!r})")
        with self._lock:
            self._position = (x, y)
            self.moves += 1
            self._entry = None  # continuous: the next tick asked for is the arrival

    def _continuous(self, a: int) -> tuple[_PixelStream, int]:
        with self._lock:
            if self._entry is None or self._current is None:
                x, y = (round(v, 9) for v in self._position)
                self._entry = int(a)
                self._current = _PixelStream(self.lab, x, y, self._q, "continuous", self._entry)
            return self._current, self._entry

    def _stream(self) -> _PixelStream:
        with self._lock:
            pos = (round(self._position[0], 9), round(self._position[1], 9))
            key = (*pos, getattr(self.lab, "filter", "none"))
            ps = self._streams.get(key)
            if ps is None:
                ps = _PixelStream(self.lab, key[0], key[1], self._q, self.start_phase)
                self._streams[key] = ps
                while len(self._streams) > 4:
                    self._streams.popitem(last=False)
            else:
                self._streams.move_to_end(key)
            return ps

    def photons(self, start_tick: int, stop_tick: int) -> tuple[np.ndarray, np.ndarray]:
        if stop_tick <= start_tick:
            return np.empty(0, np.int64), np.empty(0, np.uint8)
        if self.start_phase == "continuous":
            ps, e = self._continuous(start_tick)
            ticks = ps.ticks(max(int(start_tick) - e, 0), int(stop_tick) - e) + e
        else:
            ticks = self._stream().ticks(int(start_tick), int(stop_tick))
        return ticks, np.full(ticks.size, self.channel, dtype=np.uint8)

    def markers(self, start_tick: int, stop_tick: int) -> tuple[np.ndarray, np.ndarray]:
        """Marker events in ``[start_tick, stop_tick)`` at the current position.

        Returns
        -------
        ticks : int64[M]
            Absolute marker times, sorted.
        bits : uint8[M]
            Marker lines (1..15, see :mod:`probing.simulate.lab`).
        """
        if stop_tick <= start_tick:
            return np.empty(0, np.int64), np.empty(0, np.uint8)
        if self.start_phase == "continuous":
            ps, e = self._continuous(start_tick)
            t, b = ps.markers(max(int(start_tick) - e, 0), int(stop_tick) - e)
            t = t + e
        else:
            t, b = self._stream().markers(int(start_tick), int(stop_tick))
        if self.marker_mask != 0xF:
            b = b & np.uint8(self.marker_mask)
            t, b = t[b != 0], b[b != 0]
        return t, b

    def expected_rate_cps(self) -> float:
        """Mean recorded rate at the current position (analytic, dead time included)."""
        return self.lab.mean_detected_cps(*self.position)

    def clock_tick(self) -> int:
        """The lab clock at the current position's tick 0 (ticks since lab time 0, exact).

        The simulated TDC reports it as its free-running clock at a measurement's start
        (START_CLOCK): the lab's clock is the device's.
        """
        if self.start_phase == "continuous":
            return 0  # device tick = lab tick
        o = self._stream().origin / self._q
        if o.denominator != 1:  # origins are whole ticks by construction
            raise InputError(f"lab origin {o} is not a whole number of ticks")
        return int(o)

    def lab_origin_s(self) -> Fraction:
        """Lab time of tick 0 at the current position (exact seconds)."""
        if self.start_phase == "continuous":
            return Fraction(0)
        return self._stream().origin
