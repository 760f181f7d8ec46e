"""Scenes: the simulated lab as data (JSON/YAML), validated with pydantic.

Scene format (units in the field names; see ``scenes/*.json`` for examples)::

    {
      "exposure_s": 1.0,              # acquisition length
      "resolution_s": 4e-12,          # TDC tick Q (PicoHarp 300: 4 ps)
      "seed": 1,                      # RNG seed: same scene + seed → same stream
      "sources": [                    # summed (superposition of Poisson processes)
        {"type": "dc", "rate_cps": 1e5},
        {"type": "sinusoids", "dc_cps": 2e4,
         "tones": [{"frequency_hz": 900, "amplitude_cps": 1.5e4, "phase_rad": 0.0}]},
        {"type": "periodic", "fundamental_hz": 58.7, "dc_cps": 3e5,
         "harmonics": [{"k": 1, "amplitude_cps": 1e5, "phase_rad": 0.2}]},
        {"type": "pulse_train", "repetition_hz": 3e6, "fwhm_s": 83e-12,
         "mean_cps": 1e5, "delay_s": 1.3e-7, "tof_m": 2.0},
        {"type": "gated", "frequency_hz": 108, "duty": 0.3, "edge_s": 1e-4,
         "source": {"type": "dc", "rate_cps": 5e4}},
        {"type": "bulb", "mean_cps": 2e4, "mains_hz": 60, "modulation": 0.6},
        {"type": "sampled", "values_cps": [1e4, 3e4, 2e4], "period_s": 1e-3},
        {"type": "projector", "mean_cps": 2e6, "pattern": {"kind": "moving_disc"}},
        {"type": "telegraph", "on_cps": 9e3, "mean_on_s": 0.3, "mean_off_s": 0.5},
        {"type": "drift", "mean_cps": 8e3, "depth": 0.3, "exponent": 1.0, "fmax_hz": 40},
        {"type": "wandering", "fmax_hz": 10, "source": {"type": "pulse_train", ...}}
      ],
      "detector": {
        "quantum_efficiency": 1.0,    # Bernoulli thinning of arrivals before detection
        "dark_count_cps": 0.0,        # homogeneous dark counts
        "dead_time_s": 0.0,           # non-paralyzable (PDM SPAD: 231e-9 … 250e-9)
        "afterpulse_probability": 0.0,  # per detection; delay dead time + Exp(mean)
        "afterpulse_delay_s": 5e-8,
        "jitter_fwhm_s": 0.0,         # Gaussian timing jitter, FWHM (SPAD 68 ps ⊕ TDC 16 ps)
        "thinning": 1.0               # Bernoulli thinning of recorded timestamps (E.2.1)
      }
    }

Every source kind (``dc``, ``sinusoids``, ``periodic``, ``pulse_train``, ``gated``, ``bulb``,
``ballast``, ``led_pwm``, ``sampled``, ``projector``, ``telegraph``, ``drift``,
``wandering``; :mod:`.specs`) also takes ``delay_s``
and ``tof_m``.  The full reference is ``docs/scenes.md``.

All fluxes are photons per second *arriving at the detector*; the detected flux without dead
time is ``quantum_efficiency × thinning ×`` that (see :meth:`Scene.detected_lines`).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike
from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, ValidationError

from fluxprobe.errors import SceneError

from ..mapping_file import read_mapping
from .modulated import merge_lines, signed_lines
from .sources import Line, Source
from .specs import SourceSpec

__all__ = [
    "Scene",
    "Detector",
    "load_scene",
    "scene_from_dict",
    "E1_JITTER_FWHM_S",
    "E1_DEAD_TIME_S",
    "SPAD_JITTER_FWHM_S",
    "TDC_JITTER_FWHM_S",
]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


#: Timing jitter of the seed's hardware (E.1), FWHM: SPAD 68 ps, PicoHarp 16 ps; Gaussians
#: add in quadrature, so the recorded jitter is ``hypot(68, 16) ≈ 69.9 ps``.
SPAD_JITTER_FWHM_S = 68e-12
TDC_JITTER_FWHM_S = 16e-12
E1_JITTER_FWHM_S = math.hypot(SPAD_JITTER_FWHM_S, TDC_JITTER_FWHM_S)
#: Dead time of the PDM SPAD (E.1) and quantum efficiency at 660 nm.
E1_DEAD_TIME_S = 231e-9
E1_QUANTUM_EFFICIENCY = 0.18


class Detector(_Model):
    """SPAD + TDC effects, in the order they act (see :mod:`.generate`).

    Defaults are an ideal detector; :meth:`e1` gives the seed's hardware (E.1).
    ``afterpulse_probability`` is the chance that a detection fires the diode again
    ``dead_time_s + Exp(afterpulse_delay_s)`` later (if armed then).
    """

    quantum_efficiency: float = Field(default=1.0, gt=0, le=1)
    dark_count_cps: float = Field(default=0.0, ge=0)
    dead_time_s: float = Field(default=0.0, ge=0)
    afterpulse_probability: float = Field(default=0.0, ge=0, lt=1)
    afterpulse_delay_s: float = Field(default=50e-9, gt=0)
    jitter_fwhm_s: float = Field(default=0.0, ge=0)
    thinning: float = Field(default=1.0, gt=0, le=1)

    @classmethod
    def e1(cls, **overrides: float) -> Detector:
        """The seed's SPAD and PicoHarp: 231 ns dead time, 68 ps ⊕ 16 ps jitter."""
        kw = {"dead_time_s": E1_DEAD_TIME_S, "jitter_fwhm_s": E1_JITTER_FWHM_S}
        kw.update(overrides)
        return cls(**kw)


class Scene(_Model):
    exposure_s: float = Field(gt=0)
    resolution_s: float = Field(default=4e-12, gt=0)
    seed: int = 0
    sources: list[SourceSpec] = Field(min_length=1)
    detector: Detector = Detector()
    name: str = ""
    description: str = ""  # free text for people; ignored by the simulator

    _built: list[Source] | None = PrivateAttr(default=None)

    def built_sources(self) -> list[Source]:
        """The sources as sampling objects (built once per scene)."""
        if self._built is None:
            self._built = [s.build(self.exposure_s) for s in self.sources]
        return self._built

    def flux(self, t: ArrayLike) -> np.ndarray:
        """Incident flux (photons/s) at times t (s), all sources summed."""
        first, *rest = self.built_sources()  # a scene has at least one source
        out = first.flux(t)
        for s in rest:
            out = out + s.flux(t)
        return out

    def lines(self, fmax_hz: float) -> tuple[float, list[Line]]:
        """Incident flux as ``(dc, [(f, a, φ), …])``, lines at equal frequencies (within
        float rounding, 1e-12 relative) merged.  Gated sources list their gate harmonics up
        to ``line_harmonics`` only; one-shot sampled fluxes and huge videos have no line
        list (:class:`SceneError`)."""
        freqs, coefs = [], []
        for s in self.built_sources():
            d, ls = s.lines(fmax_hz)
            nu, z = signed_lines(d, ls)
            keep = nu >= 0
            freqs.append(nu[keep])
            coefs.append(z[keep])
        dc, out = merge_lines(np.concatenate(freqs), np.concatenate(coefs), fmax_hz, rel_floor=0.0)
        return dc, out

    @property
    def jitter_sigma_s(self) -> float:
        return self.detector.jitter_fwhm_s / (2.0 * math.sqrt(2.0 * math.log(2.0)))

    def detected_lines(self, fmax_hz: float) -> tuple[float, list[Line]]:
        """Lines of the *recorded* flux when dead time is negligible: incident × QE ×
        thinning, plus dark counts in the DC, each line × exp(−2π²σ_j²f²) for the Gaussian
        jitter (a jittered Poisson process is Poisson with the flux convolved by the jitter
        density)."""
        det = self.detector
        g = det.quantum_efficiency * det.thinning
        sj = self.jitter_sigma_s
        dc, ls = self.lines(fmax_hz)
        return (dc * det.quantum_efficiency + det.dark_count_cps) * det.thinning, [
            (f, a * g * math.exp(-2 * math.pi**2 * sj**2 * f**2), ph) for f, a, ph in ls
        ]

    def detected_flux(self, t: ArrayLike) -> np.ndarray:
        """Recorded flux (photons/s) at times t (s) when dead time is negligible."""
        det = self.detector
        sj = self.jitter_sigma_s
        srcs = [s.jittered(sj) if sj > 0 else s for s in self.built_sources()]
        out = srcs[0].flux(t)  # a scene has at least one source
        for s in srcs[1:]:
            out = out + s.flux(t)
        return (out * det.quantum_efficiency + det.dark_count_cps) * det.thinning


def scene_from_dict(data: dict) -> Scene:
    """Validate a scene dictionary; errors become one-line :class:`SceneError`."""
    try:
        return Scene.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(x) for x in err.get("loc", ()))
        raise SceneError(f"invalid scene: {loc or 'scene'}: {err.get('msg')}") from None


def load_scene(path: str | Path) -> Scene:
    """Read a scene from a JSON (or YAML) file."""
    data = read_mapping(path, what="scene", error=SceneError)
    return scene_from_dict(data)
