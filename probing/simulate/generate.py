"""Timestamp generation: sources → detector → TDC ticks.

Order of effects (physical): photons of every source arrive (superposition); each is
detected with probability ``quantum_efficiency``; dark counts are added; the SPAD's
non-paralyzable dead time removes detections within ``dead_time_s`` of the previous
detection; Gaussian jitter (``jitter_fwhm_s``) perturbs the recorded times; the TDC rounds
to its tick (seed Eq. 21: ``q(t) = Q⌊t/Q + 1/2⌋``); finally the recorded stream may be
Bernoulli-thinned (``thinning``, as the seed does in E.2.1).  Fixed seeds give identical
streams.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import SceneError
from ..stream import Stream
from .deadtime import apply_dead_time
from .scene import Scene

__all__ = ["simulate"]

_FWHM_TO_SIGMA = 1.0 / (2.0 * math.sqrt(2.0 * math.log(2.0)))


def simulate(scene: Scene, *, seed: int | None = None) -> Stream:
    """Generate one timestamp stream of a scene.

    Parameters
    ----------
    scene : Scene
    seed : int, optional
        Overrides ``scene.seed``.

    Returns
    -------
    Stream
        int64 ticks at ``scene.resolution_s``, exposure ``scene.exposure_s``.

    Raises
    ------
    SceneError
        If no photon is detected (a stream must not be empty).
    """
    rng = np.random.default_rng(scene.seed if seed is None else seed)
    det = scene.detector
    t_exp = scene.exposure_s
    parts = [s.sample(t_exp, rng) for s in scene.built_sources()]
    t = np.concatenate(parts) if parts else np.zeros(0)
    if det.quantum_efficiency < 1.0:
        t = t[rng.random(t.size) < det.quantum_efficiency]
    if det.dark_count_cps > 0:
        t = np.concatenate([t, rng.uniform(0.0, t_exp, rng.poisson(det.dark_count_cps * t_exp))])
    t.sort()
    if det.dead_time_s > 0:
        t = t[apply_dead_time(t, det.dead_time_s)]
    if det.jitter_fwhm_s > 0:
        t = t + rng.normal(0.0, det.jitter_fwhm_s * _FWHM_TO_SIGMA, t.size)
    q = scene.resolution_s
    n_exp = math.ceil(t_exp / q - 1e-9)
    ticks = np.floor(t / q + 0.5).astype(np.int64)
    ticks = ticks[(ticks >= 0) & (ticks < n_exp)]
    ticks.sort()
    if det.thinning < 1.0:
        ticks = ticks[rng.random(ticks.size) < det.thinning]
    if ticks.size == 0:
        raise SceneError("the scene produced no detected photon; raise the flux or exposure")
    return Stream(ticks, q, n_exp * q)
