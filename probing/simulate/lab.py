"""Spatial lab scenes: where the galvos point decides what the SPAD sees.

A :class:`LabScene` maps a galvo position ``(x_deg, y_deg)`` (mechanical mirror angles;
the beam turns by twice that) to a :class:`~probing.simulate.scene.Scene` — the sources
the single pixel sees there, with per-pixel brightness, time of flight and gating — and
provides the lab's *marker* events (an APD on a chopped beam, the mains phase) that the
seed uses to align pixels acquired at different times (E.3.1, E.3.2).

Geometry: the SPAD sits at the origin looking along +z (metres), x right, y up; the pixel
ray for ``(x_deg, y_deg)`` is ``(tan 2x, tan 2y, 1)``.  Laser light reaching the SPAD from
a surface point P is ``∝ albedo · cos θ_i / |P − L|²`` (Lambertian, diffused point source
L) and arrives after ``(|P − L| + |P|)/c``; times are lab times, tick 0 of a pixel being
whatever lab time its acquisition started at (see :mod:`drivers.sim_lab`).

Built-in scenes (:data:`LAB_SCENES`):

``fan`` (E.3.1)
    Two panels at a right angle (a V, 1.0–1.2 m away, 400 × 250 mm), a two-blade fan
    0.8 m away spinning at 54 Hz (blade rate 108 Hz) casting blade shadows on the panels,
    a diffused 20 MHz, 83 ps, 665 nm laser; markers when the blades chop a DC laser beam
    (bit 1: beam interrupted, bit 2: beam restored) and the laser's sync divided by 2000
    (bit 4).  Without a filter the scene is grey (albedos 0.9 blades, 0.8 panels, 0.3
    hub); through a red, green or blue filter (:meth:`LabScene.set_filter`, seed E.3.1's
    colour video) the blades and the hub are red plastic, the left panel green and the
    right one white (:attr:`FanLab.materials`).
``fan-passive`` (E.5)
    The fan seen by a SPAD array: no laser, bright ambient light (5 Mcps on the panels),
    fan at 50 Hz (blades at 100 Hz), no markers or sync.
``bottle`` (E.3.2)
    A horizontal bottle of milky water (laser pulses broadened by volume scattering, a
    bright near-specular band) in front of a dim wall, and a CFL bulb flickering at 120 Hz
    on 60 Hz mains; markers at each mains period (bit 1) and the laser's sync divided by
    2000 (bit 4).

Any plain scene file or built-in scene name gives a :class:`UniformLab` (the same flux at
every position).  :func:`lab_scene` resolves a name or a path.
"""

from __future__ import annotations

import math
from fractions import Fraction
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from fluxprobe.errors import SceneError

from .scene import Detector, Scene, load_scene, scene_from_dict
from .sources import SPEED_OF_LIGHT_M_S

__all__ = [
    "LabScene",
    "UniformLab",
    "FanLab",
    "PassiveFanLab",
    "BottleLab",
    "LAB_SCENES",
    "SYNC_MARKER_BITS",
    "FILTERS",
    "filter_name",
    "lab_scene",
    "builtin_scene_names",
]

_C = float(SPEED_OF_LIGHT_M_S)

#: marker line of the laser sync (bit 4 of the PicoHarp's marker mask, "line 3")
SYNC_MARKER_BITS = 4

#: colour filters a scan can be taken through (a gel in front of the SPAD, seed E.1)
FILTERS = ("none", "red", "green", "blue")


def filter_name(name: str | None) -> str:
    """The checked name of a colour filter: one of :data:`FILTERS`, None meaning "none".

    Raises
    ------
    SceneError
        A name not in :data:`FILTERS` (the message lists them).
    """
    f = "none" if name is None else str(name)
    if f not in FILTERS:
        raise SceneError(f"unknown filter {f!r}: one of {', '.join(FILTERS)}")
    return f


def _ray(x_deg: float, y_deg: float) -> np.ndarray:
    return np.array([math.tan(math.radians(2 * x_deg)), math.tan(math.radians(2 * y_deg)), 1.0])


def _edge_times(
    freq_hz: float, phase_cycles: Fraction, start: Fraction, stop: Fraction
) -> np.ndarray:
    """Times ``(n − phase)/f`` in ``[start, stop)`` as float seconds relative to ``start``
    (the first one exactly, then steps of 1/f)."""
    f = Fraction(freq_hz)
    n0 = math.ceil(start * f + phase_cycles)
    first = (Fraction(n0) - phase_cycles) / f - start
    span = float(stop - start)
    count = max(0, math.ceil((span - float(first)) * freq_hz - 1e-12))
    rel = float(first) + np.arange(count) / freq_hz
    return rel[(rel >= 0) & (rel < span)]


class LabScene:
    """Base of the spatial scenes (see the module docstring).

    Attributes
    ----------
    name : str
    seed : int
    resolution_s : float
        TDC tick.
    detector : Detector
    x_range_deg, y_range_deg : (float, float)
        Field of view (mechanical degrees) a default scan covers.
    """

    name = "lab"
    x_range_deg = (-5.0, 5.0)
    y_range_deg = (-5.0, 5.0)
    #: distance (m) and name of the plane a scale bar measures lengths on (None: no
    #: distance is known, a bar states angles)
    scale_plane_m: float | None = None
    scale_plane = ""

    #: the colour filter in front of the SPAD (:data:`FILTERS`); only scenes with
    #: colour data (``colour_scene``) accept one other than "none"
    filter = "none"
    colour_scene = False

    def __init__(
        self, *, seed: int = 0, resolution_s: float = 4e-12, detector: Detector | None = None
    ) -> None:
        self.seed = int(seed)
        self.resolution_s = float(resolution_s)
        self.detector = detector if detector is not None else Detector.e1(dark_count_cps=100.0)

    def set_filter(self, name: str | None) -> None:
        """Scan through colour filter ``name`` from now on (None or "none": no filter).

        Raises
        ------
        SceneError
            An unknown filter, or a colour filter on a scene without colour data.
        """
        f = filter_name(name)
        if f != "none" and not self.colour_scene:
            raise SceneError(
                f"the {self.name!r} scene has no colour data: only the fan scenes take a "
                f"colour filter, not {f!r}"
            )
        self.filter = f

    def sources_at(self, x_deg: float, y_deg: float) -> list[dict]:  # pragma: no cover
        raise NotImplementedError

    def pixel_scene(self, x_deg: float, y_deg: float, exposure_s: float = 1.0) -> Scene:
        """What the pixel at ``(x_deg, y_deg)`` sees, as a scene."""
        return scene_from_dict(
            {
                "name": f"{self.name}@({x_deg:g},{y_deg:g})",
                "exposure_s": exposure_s,
                "resolution_s": self.resolution_s,
                "seed": self.seed,
                "sources": self.sources_at(x_deg, y_deg) or [{"type": "dc", "rate_cps": 0.0}],
                "detector": self.detector.model_dump(),
            }
        )

    def mean_flux_cps(self, x_deg: float, y_deg: float) -> float:
        """Mean incident flux at a position (photons/s), from the analytic lines."""
        return float(self.pixel_scene(x_deg, y_deg).lines(0.0)[0])

    def mean_detected_cps(self, x_deg: float, y_deg: float) -> float:
        """Mean recorded rate: QE, dark counts, then dead-time throughput ``λ/(1 + λd)``
        (exact for a constant flux; the flux here varies slowly against the dead time)."""
        det = self.detector
        lam = self.mean_flux_cps(x_deg, y_deg) * det.quantum_efficiency + det.dark_count_cps
        return lam / (1.0 + lam * det.dead_time_s) * det.thinning

    #: repetition rate of the lab's pulsed laser whose sync output reaches the TDC (None:
    #: no laser sync); a divider passes every ``sync_every``-th sync to marker line
    #: ``SYNC_MARKER_BITS``, at lab times ``k·sync_every/sync_hz`` (the laser fires its
    #: pulse ``delay_s`` after its sync)
    sync_hz: float | None = None
    sync_every: int = 2000

    def markers(self, start_s: Fraction, stop_s: Fraction) -> tuple[np.ndarray, np.ndarray]:
        """Marker events in lab time ``[start_s, stop_s)``: (seconds relative to
        ``start_s`` float64[M] sorted, marker bits uint8[M]): the scene's own markers
        and the divided laser sync (bits :data:`SYNC_MARKER_BITS`)."""
        t, b = self.scene_markers(start_s, stop_s)
        if self.sync_hz is None:
            return t, b
        ts = _edge_times(self.sync_hz / self.sync_every, Fraction(0), start_s, stop_s)
        t = np.concatenate([t, ts])
        b = np.concatenate([b, np.full(ts.size, SYNC_MARKER_BITS, np.uint8)])
        order = np.argsort(t, kind="stable")
        return t[order], b[order]

    def scene_markers(self, start_s: Fraction, stop_s: Fraction) -> tuple[np.ndarray, np.ndarray]:
        """The scene's own marker events (chopped beam, mains phase), as :meth:`markers`."""
        return np.zeros(0), np.zeros(0, np.uint8)


class UniformLab(LabScene):
    """The same scene at every galvo position (a plain scene file as a lab)."""

    def __init__(self, scene: Scene) -> None:
        super().__init__(seed=scene.seed, resolution_s=scene.resolution_s, detector=scene.detector)
        self.scene = scene
        self.name = scene.name or "uniform"

    def sources_at(self, x_deg: float, y_deg: float) -> list[dict]:
        return [s.model_dump() for s in self.scene.sources]

    def pixel_scene(self, x_deg: float, y_deg: float, exposure_s: float = 1.0) -> Scene:
        if exposure_s == self.scene.exposure_s:
            return self.scene
        return scene_from_dict({**self.scene.model_dump(), "exposure_s": exposure_s})


class FanLab(LabScene):
    """The fan experiment of E.3.1 (see the module docstring for the layout)."""

    name = "fan"
    x_range_deg = (-6.0, 6.0)
    y_range_deg = (-4.0, 4.0)
    rotation_hz = 54.0
    blades = 2
    blade_width_deg = 60.0
    fan_z_m = 0.8
    scale_plane_m = fan_z_m
    scale_plane = "fan plane"
    fan_center = (0.03, -0.01)
    fan_radius_m = 0.09
    hub_radius_m = 0.015
    laser_pos = np.array([0.15, 0.12, 0.0])
    laser_hz = 20e6
    sync_hz: float | None = laser_hz
    laser_fwhm_s = 83e-12
    laser_delay_s = 5e-9
    laser_gain = 1.1e5  # cps·m² per unit albedo·cosθ at the SPAD
    ambient_cps = 5000.0
    colour_scene = True
    #: reflectance of each material: ``none`` the grey albedo seen without a filter (of
    #: the ambient light and the laser alike); ``red``/``green``/``blue`` the white ambient
    #: light's reflectance seen through that gel, its transmission included (the
    #: simulated gels pass white as 0.30 : 0.40 : 0.75, which the seed's channel gains
    #: 1 : 0.75 : 0.4 balance); ``laser`` the albedo at the laser's 665 nm
    materials = {
        "blade": {"none": 0.9, "red": 0.33, "green": 0.04, "blue": 0.06, "laser": 0.9},
        "hub": {"none": 0.3, "red": 0.11, "green": 0.012, "blue": 0.02, "laser": 0.3},
        "panel_left": {"none": 0.8, "red": 0.03, "green": 0.32, "blue": 0.2, "laser": 0.005},
        "panel_right": {"none": 0.8, "red": 0.3, "green": 0.4, "blue": 0.75, "laser": 0.8},
    }
    #: the gels' transmission at the laser's 665 nm
    laser_transmission = {"none": 1.0, "red": 0.9, "green": 0.02, "blue": 0.01}
    edge_s = 2e-5  # blade edge blur (the pixel footprint crossing time)
    marker_point = (0.09, -0.01)  # where the DC laser beam crosses the fan plane

    @property
    def blade_hz(self) -> float:
        return self.blades * self.rotation_hz

    @property
    def duty(self) -> float:
        return self.blade_width_deg / (360.0 / self.blades)

    def _blade_phase(self, px: float, py: float) -> float | None:
        """Gate phase (rad) of the blades at fan-plane point (px, py); None: off the fan."""
        cx, cy = self.fan_center
        r = math.hypot(px - cx, py - cy)
        if r >= self.fan_radius_m or r < self.hub_radius_m:
            return None
        psi = math.atan2(py - cy, px - cx)
        # blade edge angle θ(t) = 2π·f_rot·t; covered when frac(f_blade·t − ψ·B/2π) < duty
        return math.remainder(-psi * self.blades, 2 * math.pi)

    def albedo(self, material: str) -> tuple[float, float]:
        """(ambient, laser) reflectance of ``material`` through the filter in force."""
        m = self.materials[material]
        if self.filter == "none":
            return m["none"], m["none"]
        return m[self.filter], m["laser"] * self.laser_transmission[self.filter]

    def _panel_hit(self, d: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """(point, normal) where the ray meets the V of panels, or None."""
        for sign in (+1.0, -1.0):  # plane A: z = 1.2 + x (x ≤ 0); plane B: z = 1.2 − x
            s = 1.2 / (1.0 - sign * d[0])
            p = s * d
            if (sign > 0 and -0.2 <= p[0] <= 0) or (sign < 0 and 0 <= p[0] <= 0.2):
                if abs(p[1]) <= 0.125:
                    n = np.array([sign, 0.0, -1.0]) / math.sqrt(2)
                    return p, n
        return None

    def _laser(self, p: np.ndarray, n: np.ndarray, albedo: float) -> dict:
        to_l = self.laser_pos - p
        dist = float(np.linalg.norm(to_l))
        cos_i = max(0.0, float(np.dot(n, to_l)) / dist)
        path = dist + float(np.linalg.norm(p))
        return {
            "type": "pulse_train",
            "repetition_hz": self.laser_hz,
            "fwhm_s": self.laser_fwhm_s,
            "mean_cps": self.laser_gain * albedo * cos_i / dist**2,
            "delay_s": self.laser_delay_s,
            "tof_m": path,
        }

    def _gate(self, phase: float, src: dict, invert: bool) -> dict:
        return {
            "type": "gated",
            "frequency_hz": self.blade_hz,
            "duty": self.duty,
            "phase_rad": phase,
            "edge_s": self.edge_s,
            "invert": invert,
            "source": src,
        }

    def sources_at(self, x_deg: float, y_deg: float) -> list[dict]:
        d = _ray(x_deg, y_deg)
        out: list[dict] = []
        fp = d * (self.fan_z_m / d[2])
        cx, cy = self.fan_center
        on_hub = math.hypot(fp[0] - cx, fp[1] - cy) < self.hub_radius_m
        blade = self._blade_phase(fp[0], fp[1])
        fan_n = np.array([0.0, 0.0, -1.0])
        if on_hub:
            amb, las = self.albedo("hub")
            return [self._laser(fp, fan_n, las), {"type": "dc", "rate_cps": amb * self.ambient_cps}]
        if blade is not None:  # the blades pass in front: blade light while covered
            amb, las = self.albedo("blade")
            out.append(self._gate(blade, self._laser(fp, fan_n, las), invert=False))
            out.append(
                self._gate(blade, {"type": "dc", "rate_cps": amb * self.ambient_cps}, invert=False)
            )
        hit = self._panel_hit(d)
        if hit is None:
            behind = [{"type": "dc", "rate_cps": 0.05 * self.ambient_cps}]
        else:
            p, n = hit
            amb, las = self.albedo("panel_left" if p[0] <= 0 else "panel_right")
            laser: dict[str, Any] | None = self._laser(p, n, las)
            # blade shadow: the laser ray to P crosses the fan plane at q
            a = (self.fan_z_m - self.laser_pos[2]) / (p[2] - self.laser_pos[2])
            q = self.laser_pos + a * (p - self.laser_pos)
            shadow = self._blade_phase(q[0], q[1])
            if math.hypot(q[0] - cx, q[1] - cy) < self.hub_radius_m:
                laser = None
            elif shadow is not None and laser is not None:
                laser = self._gate(shadow, laser, invert=True)
            behind = [{"type": "dc", "rate_cps": amb * self.ambient_cps}]
            if laser is not None:
                behind.append(laser)
        if blade is not None:
            behind = [self._gate(blade, s, invert=True) for s in behind]
        return out + behind

    def scene_markers(self, start_s: Fraction, stop_s: Fraction) -> tuple[np.ndarray, np.ndarray]:
        phase = self._blade_phase(*self.marker_point)
        assert phase is not None
        on = Fraction(phase / (2 * math.pi))  # gate turns on where f·t + phase/2π ∈ ℤ
        off = on - Fraction(self.duty)
        t_on = _edge_times(self.blade_hz, on, start_s, stop_s)
        t_off = _edge_times(self.blade_hz, off, start_s, stop_s)
        t = np.concatenate([t_on, t_off])
        bits = np.concatenate([np.full(t_on.size, 1, np.uint8), np.full(t_off.size, 2, np.uint8)])
        order = np.argsort(t, kind="stable")
        return t[order], bits[order]


class PassiveFanLab(FanLab):
    """The fan of E.3.1 seen passively, as by the SPAD array of E.5 (Seets et al.'s fan).

    No laser: the blades and panels reflect bright ambient light only (``ambient_cps``
    photons/s on the panels), so the flux is the blade gate's harmonics of ``blade_hz``
    and the array's dead time matters (``λd`` ≈ 0.2 at 4 Mcps and 50 ns).  The fan turns
    at 50 Hz (blades at 100 Hz).
    """

    name = "fan-passive"
    ambient_cps = 5e6
    rotation_hz = 50.0  # blades at 100 Hz: on the 1/W grid of exposures of k·10 ms
    sync_hz = None

    def _laser(self, p: np.ndarray, n: np.ndarray, albedo: float) -> dict:
        return {"type": "dc", "rate_cps": 0.0}


class BottleLab(LabScene):
    """The bottle experiment of E.3.2 (see the module docstring for the layout)."""

    name = "bottle"
    x_range_deg = (-6.0, 6.0)
    y_range_deg = (-2.0, 2.0)
    laser_pos = np.array([0.15, 0.12, 0.0])
    laser_hz = 20e6
    sync_hz = laser_hz
    mains_hz = 60.0
    scale_plane_m = 0.95
    scale_plane = "bottle's plane"

    def _bottle(self, d: np.ndarray) -> tuple[np.ndarray, float, float] | None:
        """Fan-plane style hit on the bottle silhouette: (point, depth fraction) or None."""
        z = 0.95
        p = d * (z / d[2])
        x, y = p[0], p[1] + 0.01
        if -0.19 <= x <= 0.0:
            r = 0.04
        elif 0.0 < x <= 0.06:
            r = 0.04 - (0.025 * min(1.0, x / 0.02))
        else:
            return None
        if abs(y) >= r:
            return None
        return p, y / r, r

    def sources_at(self, x_deg: float, y_deg: float) -> list[dict]:
        d = _ray(x_deg, y_deg)
        hit = self._bottle(d)
        bulb = d * (0.9 / d[2])
        if hit is not None:
            p, v, r = hit
            chord = 2 * r * math.sqrt(1 - v * v)
            to_l = float(np.linalg.norm(self.laser_pos - p))
            gain = 2.0e5 * math.sqrt(1 - v * v) + 2.0e5 * math.exp(-(((v - 0.55) / 0.08) ** 2))
            return [
                {
                    "type": "pulse_train",
                    "repetition_hz": self.laser_hz,
                    "fwhm_s": 83e-12 + chord * 1.33 / _C,
                    "mean_cps": gain,
                    "delay_s": 5e-9 + 0.5 * chord * 1.33 / _C,
                    "tof_m": to_l + float(np.linalg.norm(p)),
                },
                {"type": "dc", "rate_cps": 1500.0},
            ]
        if math.hypot(bulb[0] - 0.14, bulb[1]) < 0.03:
            return [
                {"type": "bulb", "mean_cps": 1.7e5, "mains_hz": self.mains_hz, "modulation": 0.6}
            ]
        p = d * (1.2 / d[2])
        to_l = float(np.linalg.norm(self.laser_pos - p))
        cos_i = abs(float(self.laser_pos[2] - p[2])) / to_l
        return [
            {
                "type": "pulse_train",
                "repetition_hz": self.laser_hz,
                "fwhm_s": 83e-12,
                "mean_cps": 3.0e3 * cos_i / to_l**2,
                "delay_s": 5e-9,
                "tof_m": to_l + float(np.linalg.norm(p)),
            },
            {"type": "dc", "rate_cps": 600.0},
        ]

    def scene_markers(self, start_s: Fraction, stop_s: Fraction) -> tuple[np.ndarray, np.ndarray]:
        t = _edge_times(self.mains_hz, Fraction(0), start_s, stop_s)
        return t, np.full(t.size, 1, np.uint8)


LAB_SCENES: dict[str, type[LabScene]] = {
    "fan": FanLab,
    "bottle": BottleLab,
    "fan-passive": PassiveFanLab,
}


def builtin_scene_names() -> list[str]:
    """Names of the packaged plain scenes (``probing/scenes/*.json``)."""
    root = resources.files("fluxprobe.probing").joinpath("scenes")
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".json"))


def lab_scene(name_or_path: str | Path | None = None, *, seed: int | None = None) -> LabScene:
    """A lab scene by name (``fan``, ``bottle``, a packaged scene) or scene file path.

    Raises
    ------
    SceneError
        Unknown name, or an unreadable / invalid file.
    """
    key = "fan" if name_or_path is None else str(name_or_path)
    if key in LAB_SCENES:
        return LAB_SCENES[key](seed=0 if seed is None else seed)
    p = Path(key)
    if p.suffix.lower() in (".json", ".yaml", ".yml") or p.exists():
        scene = load_scene(p)
    elif key in builtin_scene_names():
        ref = resources.files("fluxprobe.probing").joinpath("scenes", f"{key}.json")
        with resources.as_file(ref) as path:
            scene = load_scene(path)
    else:
        known = ", ".join(sorted(LAB_SCENES) + builtin_scene_names())
        raise SceneError(f"unknown scene {key!r}: give a scene file or one of {known}")
    if seed is not None:
        scene = scene_from_dict({**scene.model_dump(), "seed": int(seed)})
    return UniformLab(scene)
