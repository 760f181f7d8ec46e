"""A small simulated fan scan (seed E.3.1) with its alignment signals and analytic truth.

Every pixel is acquired by the simulated lab's photon source (``drivers.sim_lab``) with a
random lab start (as a real scan), so its ticks count from its own origin; the laser sync
edges (lab times n/f_laser) and the blade markers are given in the pixel's own ticks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from fluxprobe.drivers.sim_lab import LabPhotonSource
from fluxprobe.probing.flux import FluxFunction
from fluxprobe.probing.simulate.lab import FanLab
from fluxprobe.probing.simulate.sources import SPEED_OF_LIGHT_M_S
from fluxprobe.storage.scan import scan_order


@dataclass
class FanScan:
    lab: FanLab
    nx: int
    ny: int
    dwell_s: float
    dwell_ticks: int
    q: Fraction
    positions: np.ndarray  # [P, 2] degrees, scan order
    ix: np.ndarray
    iy: np.ndarray
    ticks: list  # per pixel, own ticks
    lab_origins: list  # Fraction seconds: lab time of each pixel's tick 0
    sync_ticks: list  # sync edges near each marker and near the start (own ticks)
    marker_ticks: list
    marker_bits: list

    @property
    def device_starts(self) -> np.ndarray:
        """Each pixel's tick 0 on the lab's clock (ticks since lab time 0): the truth a TDC
        with a free-running clock on the lab's time base reports."""
        out = []
        for o in self.lab_origins:
            t = o / self.q
            assert t.denominator == 1
            out.append(int(t))
        return np.array(out, np.int64)

    @property
    def n_pixels(self) -> int:
        return self.nx * self.ny

    def scene(self, p):
        return self.lab.pixel_scene(*self.positions[p], exposure_s=self.dwell_s)

    def throughput(self, p) -> float:
        """Dead-time throughput of the pixel's mean detected rate (≈ 1/(1 + λd))."""
        det = self.lab.detector
        lam = self.lab.mean_flux_cps(*self.positions[p]) * det.quantum_efficiency
        return 1.0 / (1.0 + lam * det.dead_time_s)

    def tof_s(self, p) -> float | None:
        """Laser delay + time of flight of the pixel's laser light (s), None if unlit."""
        out = []

        def walk(d):
            if d.get("type") == "pulse_train":
                out.append(d["delay_s"] + d["tof_m"] / float(SPEED_OF_LIGHT_M_S))
            if "source" in d:
                walk(d["source"])

        for s in self.lab.sources_at(*self.positions[p]):
            walk(s)
        return min(out) if out else None

    def lab_time(self, p, origin_tick: int) -> Fraction:
        return self.lab_origins[p] + int(origin_tick) * self.q

    def low_flux(self, p, origin_tick: int, fmax_hz: float = 2e6) -> tuple[FluxFunction, Fraction]:
        """Analytic detected flux below fmax (lines), and the lab time of common time 0."""
        dc, lines = self.scene(p).detected_lines(fmax_hz)
        g = self.throughput(p)
        ff = FluxFunction.from_lines(dc * g, [(f, a * g, ph) for f, a, ph in lines])
        return ff, self.lab_time(p, origin_tick)

    def true_frames(self, p, origin_tick, start_s, fps, n, sub: int = 16) -> np.ndarray:
        """Frames of the analytic detected flux by midpoint sub-sampling (fast frames)."""
        t0 = float(self.lab_time(p, origin_tick) + Fraction(start_s))
        h = 1.0 / fps
        t = t0 + (np.arange(n)[:, None] + (np.arange(sub)[None, :] + 0.5) / sub) * h
        scene = self.scene(p)
        return scene.detected_flux(t).mean(axis=1) * self.throughput(p)


def fan_scan(
    nx: int = 8, ny: int = 6, dwell_s: float = 0.03, seed: int = 0, start_phase: str = "random"
) -> FanScan:
    lab = FanLab(seed=seed)
    q = Fraction(4, 10**12)
    n_exp = math.ceil(Fraction(repr(dwell_s)) / q)
    xs = np.linspace(*lab.x_range_deg, nx)
    ys = np.linspace(*lab.y_range_deg, ny)
    ix, iy = scan_order(nx, ny, "serpentine")
    src = LabPhotonSource(lab, start_phase=start_phase)
    period = 1 / (Fraction(int(lab.laser_hz)) * q)  # ticks per laser period
    pos, ticks, origins, syncs, mt, mb = [], [], [], [], [], []
    for i in range(nx * ny):
        x, y = float(xs[ix[i]]), float(ys[iy[i]])
        src.set_position(x, y)
        pos.append((x, y))
        ticks.append(src.photons(0, n_exp)[0])
        m, b = src.markers(0, n_exp)
        mt.append(m)
        mb.append(b)
        o = src.lab_origin_s()
        origins.append(o)
        # sync edges at lab n/f: own tick (n/f − o)/Q; a few around each marker and tick 0
        first = (o * Fraction(int(lab.laser_hz))).__ceil__()  # first edge at or after o
        e0 = (Fraction(first, int(lab.laser_hz)) - o) / q
        near = [0] + [int(v) for v in m]
        edges = set()
        for t in near:
            k = round((t - e0) / period)
            for d in (-1, 0, 1):
                e = math.floor(e0 + (k + d) * period + Fraction(1, 2))
                if 0 <= e < n_exp:
                    edges.add(e)
        syncs.append(np.array(sorted(edges), np.int64))
    return FanScan(lab, nx, ny, dwell_s, n_exp, q, np.array(pos), ix, iy, ticks, origins,
                   syncs, mt, mb)  # fmt: skip


def write_scan(path, scan: FanScan, start_phase: str = "random", device_clock: bool = False):
    """The scan as a scan store (serpentine, the simulated lab's scene metadata); with
    ``device_clock`` each pixel's start on the lab's clock too (``start_clock: "device"``)."""
    from fluxprobe.storage import ScanWriter

    meta = {"scene": {"lab": "fan", "seed": scan.lab.seed, "start_phase": start_phase}}
    xr = [float(scan.lab.x_range_deg[0]), float(scan.lab.x_range_deg[1])]
    yr = [float(scan.lab.y_range_deg[0]), float(scan.lab.y_range_deg[1])]
    with ScanWriter(
        path, scan.nx, scan.ny, scan.q, scan.dwell_s, pattern="serpentine", x_range=xr,
        y_range=yr, metadata=meta,
    ) as w:  # fmt: skip
        for i, t in enumerate(scan.ticks):
            start = int(scan.device_starts[i]) if device_clock else None
            w.write_pixel(i, t, scan.positions[i], start_tick=start)
    return path
