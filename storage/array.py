"""Simulated SPAD arrays (seed E.5): every pixel of an nx×ny array on one clock.

An *array store* is a scan store (``FORMAT.md``) whose pixels were all exposed at once
on one clock: every pixel's tick 0 is the same instant, so the pixels share a common time
origin by construction and need no sync or marker records.  It is marked by the root
attribute ``array = {"clock": "common", "dead_time_s": d}``; :func:`storage.imaging.
scan_alignment` aligns such a store as ``"common-clock"``.  The pixel order is raster
(row after row), the positions are each pixel's viewing direction (lab degrees).

:func:`simulate_array` writes one from a lab scene (default
:class:`probing.simulate.lab.PassiveFanLab`): each pixel is the scene's flux at its
viewing direction, Poisson arrivals from lab time 0 and a non-paralyzable dead time per
pixel (independent detectors, independent seeds).
"""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np

from fluxprobe.errors import InputError
from fluxprobe.probing.phase import exact_resolution
from fluxprobe.probing.simulate.generate import StreamGenerator
from fluxprobe.probing.simulate.lab import LabScene, PassiveFanLab
from fluxprobe.probing.simulate.scene import Detector

from .scan import ScanWriter, scan_order

__all__ = ["simulate_array", "array_view", "is_array", "DEFAULT_ARRAY_DEAD_TIME_S"]

#: per-pixel dead time of the simulated array (s); E.5 gives none for its SPAD array, 50 ns
#: is typical of SPAD-array pixels (and makes λd ≈ 0.2 on the bright fan)
DEFAULT_ARRAY_DEAD_TIME_S = 50e-9

_SEGMENT_PHOTONS = 8192.0


def is_array(attrs: object) -> bool:
    """Whether a store's root attributes mark an array store (one common clock)."""
    a = attrs.get("array") if hasattr(attrs, "get") else None
    return isinstance(a, dict) and a.get("clock") == "common"


def array_view(lab: LabScene, nx: int, ny: int) -> np.ndarray:
    """Viewing direction of every array pixel, raster order: float64[nx·ny, 2] (degrees)."""
    xs = np.linspace(*lab.x_range_deg, nx)
    ys = np.linspace(*lab.y_range_deg, ny)
    ix, iy = scan_order(nx, ny, "raster")
    return np.column_stack([xs[ix], ys[iy]])


def simulate_array(
    path: str | Path,
    *,
    nx: int = 8,
    ny: int = 6,
    exposure_s: float = 0.02,
    dead_time_s: float = DEFAULT_ARRAY_DEAD_TIME_S,
    lab: LabScene | None = None,
    seed: int = 0,
    overwrite: bool = False,
) -> Path:
    """Simulate a SPAD array viewing a lab scene and write it as an array store.

    Parameters
    ----------
    path : str or Path
        Store directory to create.
    nx, ny : int
        Pixels per row and rows.
    exposure_s : float
        Exposure of the whole array (s), from lab time 0 for every pixel.
    dead_time_s : float
        Non-paralyzable dead time of every pixel (s).
    lab : LabScene, optional
        What the array sees (default :class:`PassiveFanLab` with ``seed``); its
        detector's dead time is replaced by ``dead_time_s`` (in a copy), its tick (``resolution_s``)
        is the array clock's.
    seed : int
        Seed of the lab (when ``lab`` is not given) and of the arrivals.
    overwrite : bool
        Replace an existing store.

    Returns
    -------
    Path
        The store.
    """
    d = float(dead_time_s)
    if not math.isfinite(d) or d < 0:
        raise InputError(f"dead_time_s must be a non-negative number of seconds, got {d!r}")
    e = float(exposure_s)
    if not math.isfinite(e) or e <= 0:
        raise InputError(f"exposure_s must be a positive number of seconds, got {e!r}")
    lab = PassiveFanLab(seed=seed) if lab is None else copy.copy(lab)
    lab.detector = Detector(**{**lab.detector.model_dump(), "dead_time_s": d})
    pos = array_view(lab, int(nx), int(ny))
    meta = {
        "array": {"clock": "common", "dead_time_s": d},
        "dead_time_s": d,
        "device": {"kind": "simulated SPAD array"},
        "scene": {"lab": lab.name, "seed": lab.seed, "start_phase": "aligned"},
    }
    path = Path(path)
    with ScanWriter(
        path, int(nx), int(ny), exact_resolution(lab.resolution_s), e, pattern="raster",
        x_range=list(lab.x_range_deg), y_range=list(lab.y_range_deg), metadata=meta,
        overwrite=overwrite,
    ) as w:  # fmt: skip
        q = w.resolution
        n_exp = int(w.dwell_ticks)
        for i, (x, y) in enumerate(pos):
            scene = lab.pixel_scene(float(x), float(y), exposure_s=e)
            ss = np.random.SeedSequence([int(seed), int(nx), int(ny), i])
            gen = StreamGenerator(
                scene, seed=int(ss.generate_state(1, np.uint64)[0] >> 1), stop_tick=n_exp
            )
            rate = max(gen.rate_bound_cps, 1.0)
            seg = max(1, int(_SEGMENT_PHOTONS / (rate * float(q))))
            gen.segment_ticks = seg
            parts = [gen.segment(k) for k in range(-(-n_exp // seg))]
            t = np.concatenate(parts) if parts else np.zeros(0, np.int64)
            if t.size > 1 and np.any(np.diff(t) < 0):  # jitter across a segment boundary
                t.sort(kind="stable")
            w.write_pixel(i, t[(t >= 0) & (t < n_exp)], (float(x), float(y)))
    return path
