"""Timestamp generation: sources → detector → TDC ticks, in memory-bounded segments.

Order of effects (physical): photons of every source arrive (superposition); each is
detected with probability ``quantum_efficiency``; dark counts are added; the SPAD's
non-paralyzable dead time removes detections within ``dead_time_s`` of the previous
detection, and detections may afterpulse (:mod:`.detection`); Gaussian jitter
(``jitter_fwhm_s``) perturbs the recorded times; the TDC rounds to its tick (seed Eq. 21:
``q(t) = Q⌊t/Q + 1/2⌋``); finally the recorded stream may be Bernoulli-thinned
(``thinning``, as the seed does in E.2.1).  Fixed seeds give identical streams.

Segments.  Long or bright exposures are generated in segments of whole ticks, each with
its own generator seeded ``(seed, segment index)`` and with every source time-shifted to
the segment start by an exact rational offset (phases reduced exactly, see
:meth:`sources.PulseTrainSource.shifted`); the dead-time / afterpulse state carries over
the boundary, so the result is one process, not a concatenation of independent ones.
Memory is bounded by the segment (about :data:`SEGMENT_PHOTONS` arrivals), not the
exposure.  A scene whose whole exposure fits one segment is generated in one piece from
``default_rng(seed)`` (the stream of earlier versions, bit for bit).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from fractions import Fraction

import numpy as np

from fluxprobe.errors import SceneError

from ..phase import exact_resolution
from ..stream import Stream
from .detection import DetectorState, detect
from .scene import Scene
from .sources import Source

__all__ = ["simulate", "StreamGenerator", "SEGMENT_PHOTONS"]

_FWHM_TO_SIGMA = 1.0 / (2.0 * math.sqrt(2.0 * math.log(2.0)))

SEGMENT_PHOTONS = 1 << 22  # expected arrivals per segment (≈ 0.3 GB of temporaries at most)


class StreamGenerator:
    """Generate a scene's detected ticks segment by segment.

    Parameters
    ----------
    scene : Scene
    seed : int, optional
        Overrides ``scene.seed``.
    origin_s : Fraction or float
        Scene time of tick 0 (the lab clock at the start of an acquisition).
    segment_ticks : int, optional
        Segment length in ticks (default: about :data:`SEGMENT_PHOTONS` arrivals).
    stop_tick : int, optional
        Ticks at or past this are dropped (the exposure); default unlimited.

    Segments must be asked for in order (``segment(0)``, ``segment(1)``, …) because the
    detector state carries over; asking for an earlier one regenerates from segment 0.
    """

    def __init__(
        self,
        scene: Scene,
        *,
        seed: int | None = None,
        origin_s: Fraction | float = 0,
        segment_ticks: int | None = None,
        stop_tick: int | None = None,
    ) -> None:
        self.scene = scene
        self.seed = scene.seed if seed is None else int(seed)
        self.q = exact_resolution(scene.resolution_s)
        self.q_s = float(self.q)
        self.origin = Fraction(origin_s)
        self.sources = scene.built_sources()
        det = scene.detector
        self.det = det
        self.sigma_s = scene.jitter_sigma_s
        rate = sum(s.rate_bound_cps for s in self.sources) + det.dark_count_cps
        self.rate_bound_cps = rate
        if segment_ticks is None:
            seconds = SEGMENT_PHOTONS / max(rate, 1.0)
            segment_ticks = max(1, int(seconds / self.q_s))
        self.segment_ticks = int(segment_ticks)
        self.stop_tick = stop_tick
        self._next = 0
        self._state = DetectorState()

    def _shifted_sources(self, start: Fraction) -> list[Source]:
        return [s.shifted(start) for s in self.sources] if start != 0 else self.sources

    def segment(self, k: int) -> np.ndarray:
        """Detected ticks (absolute, sorted) generated in segment ``k``.

        Jitter can move a tick a few σ past either end of the segment's tick range;
        callers that cut the axis into ranges take neighbouring segments into account.
        """
        if k < self._next:
            self._next, self._state = 0, DetectorState()
        while self._next < k:
            self._segment(self._next)
        return self._segment(k)

    def _segment(self, k: int) -> np.ndarray:
        start_tick = k * self.segment_ticks
        n_ticks = self.segment_ticks
        if self.stop_tick is not None:
            n_ticks = max(0, min(n_ticks, self.stop_tick - start_tick))
        duration = float(n_ticks * self.q)
        rng = np.random.default_rng([self.seed, k])
        out = generate_segment(
            self._shifted_sources(self.origin + start_tick * self.q),
            self.scene,
            duration,
            start_tick,
            rng,
            self._state,
            stop_tick=self.stop_tick,
        )
        self._state.advance(duration)
        self._next = k + 1
        return out


def generate_segment(
    sources: Iterable[Source],
    scene: Scene,
    duration_s: float,
    start_tick: int,
    rng: np.random.Generator,
    state: DetectorState | None,
    stop_tick: int | None = None,
) -> np.ndarray:
    """One segment: arrivals in ``[0, duration_s)`` → sorted absolute ticks (see module)."""
    det = scene.detector
    parts = [s.sample(duration_s, rng) for s in sources]
    t = np.concatenate(parts) if parts else np.zeros(0)
    if det.quantum_efficiency < 1.0:
        t = t[rng.random(t.size) < det.quantum_efficiency]
    if det.dark_count_cps > 0:
        t = np.concatenate(
            [t, rng.uniform(0.0, duration_s, rng.poisson(det.dark_count_cps * duration_s))]
        )
    t.sort()
    t = detect(
        t,
        duration_s,
        det.dead_time_s,
        det.afterpulse_probability,
        det.afterpulse_delay_s,
        rng,
        state,
    )
    if det.jitter_fwhm_s > 0:
        t = t + rng.normal(0.0, det.jitter_fwhm_s * _FWHM_TO_SIGMA, t.size)
    q = float(exact_resolution(scene.resolution_s))
    ticks = np.floor(t / q + 0.5).astype(np.int64)
    if start_tick:
        ticks += start_tick
    hi = np.iinfo(np.int64).max if stop_tick is None else stop_tick
    ticks = ticks[(ticks >= 0) & (ticks < hi)]
    ticks.sort()
    if det.thinning < 1.0:
        ticks = ticks[rng.random(ticks.size) < det.thinning]
    return ticks


def simulate(
    scene: Scene, *, seed: int | None = None, segment_photons: int | None = None
) -> Stream:
    """Generate one timestamp stream of a scene.

    Parameters
    ----------
    scene : Scene
    seed : int, optional
        Overrides ``scene.seed``.
    segment_photons : int, optional
        Expected arrivals per segment (default :data:`SEGMENT_PHOTONS`); memory is
        bounded by it, not by the exposure.

    Returns
    -------
    Stream
        int64 ticks at ``scene.resolution_s``, exposure ``scene.exposure_s``.

    Raises
    ------
    SceneError
        If no photon is detected (a stream must not be empty).
    """
    q = scene.resolution_s
    t_exp = scene.exposure_s
    n_exp = math.ceil(t_exp / q - 1e-9)
    seed_ = scene.seed if seed is None else seed
    per_seg = SEGMENT_PHOTONS if segment_photons is None else int(segment_photons)
    sources = scene.built_sources()
    rate = sum(s.rate_bound_cps for s in sources) + scene.detector.dark_count_cps
    if rate * t_exp <= per_seg:
        rng = np.random.default_rng(seed_)
        ticks = generate_segment(sources, scene, t_exp, 0, rng, None, stop_tick=n_exp)
    else:
        seg_ticks = max(1, int(per_seg / rate / float(exact_resolution(q))))
        gen = StreamGenerator(scene, seed=seed_, segment_ticks=seg_ticks, stop_tick=n_exp)
        n_seg = -(-n_exp // seg_ticks)
        chunks = [gen.segment(k) for k in range(n_seg)]
        ticks = np.concatenate(chunks)
        if ticks.size > 1 and np.any(np.diff(ticks) < 0):  # jitter across a boundary
            ticks.sort(kind="stable")
    if ticks.size == 0:
        raise SceneError("the scene produced no detected photon; raise the flux or exposure")
    return Stream(ticks, q, n_exp * q, exposure_source="scene")
