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
         "mean_cps": 1e5, "delay_s": 1.3e-7}
      ],
      "detector": {
        "quantum_efficiency": 1.0,    # Bernoulli thinning of arrivals before detection
        "dark_count_cps": 0.0,        # homogeneous dark counts
        "dead_time_s": 0.0,           # non-paralyzable (PDM SPAD: 231e-9 … 250e-9)
        "jitter_fwhm_s": 0.0,         # Gaussian timing jitter, FWHM (SPAD 68 ps ⊕ TDC 16 ps)
        "thinning": 1.0               # Bernoulli thinning of recorded timestamps (E.2.1)
      }
    }

All fluxes are photons per second *arriving at the detector*; the detected flux without dead
time is ``quantum_efficiency × thinning ×`` that (see :meth:`Scene.detected_lines`).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated, Literal, Union

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from ..errors import SceneError
from . import sources as src

__all__ = ["Scene", "Detector", "load_scene", "scene_from_dict"]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class DCSpec(_Model):
    type: Literal["dc"] = "dc"
    rate_cps: float = Field(ge=0)

    def build(self):
        return src.DCSource(self.rate_cps)


class Tone(_Model):
    frequency_hz: float = Field(gt=0)
    amplitude_cps: float = Field(ge=0)
    phase_rad: float = 0.0


class SinusoidsSpec(_Model):
    type: Literal["sinusoids"] = "sinusoids"
    dc_cps: float = Field(ge=0)
    tones: list[Tone] = []

    @model_validator(mode="after")
    def _nonnegative(self):
        total = sum(t.amplitude_cps for t in self.tones)
        if total > self.dc_cps * (1 + 1e-12):
            raise ValueError(
                f"sinusoids: amplitudes sum to {total:g} cps, more than dc_cps {self.dc_cps:g}:"
                f" the flux would go negative"
            )
        return self

    def build(self):
        return src.SinusoidSource(
            self.dc_cps, tuple((t.frequency_hz, t.amplitude_cps, t.phase_rad) for t in self.tones)
        )


class Harmonic(_Model):
    k: int = Field(ge=1)
    amplitude_cps: float = Field(ge=0)
    phase_rad: float = 0.0


class PeriodicSpec(_Model):
    type: Literal["periodic"] = "periodic"
    fundamental_hz: float = Field(gt=0)
    dc_cps: float = Field(ge=0)
    harmonics: list[Harmonic] = []

    @model_validator(mode="after")
    def _nonnegative(self):
        total = sum(h.amplitude_cps for h in self.harmonics)
        if total > self.dc_cps * (1 + 1e-12):
            raise ValueError("periodic: harmonic amplitudes exceed dc_cps (negative flux)")
        return self

    def build(self):
        return src.PeriodicSource(
            self.fundamental_hz,
            self.dc_cps,
            tuple((h.k, h.amplitude_cps, h.phase_rad) for h in self.harmonics),
        )


class PulseTrainSpec(_Model):
    type: Literal["pulse_train"] = "pulse_train"
    repetition_hz: float = Field(gt=0)
    fwhm_s: float = Field(gt=0)
    mean_cps: float = Field(ge=0)
    delay_s: float = 0.0

    @model_validator(mode="after")
    def _narrow(self):
        if self.fwhm_s * 16 / 2.3548 > 1.0 / self.repetition_hz:
            raise ValueError("pulse_train: fwhm_s too wide for the period (need period > 16σ)")
        return self

    def build(self):
        return src.PulseTrainSource(self.repetition_hz, self.fwhm_s, self.mean_cps, self.delay_s)


SourceSpec = Annotated[
    Union[DCSpec, SinusoidsSpec, PeriodicSpec, PulseTrainSpec], Field(discriminator="type")
]


class Detector(_Model):
    quantum_efficiency: float = Field(default=1.0, gt=0, le=1)
    dark_count_cps: float = Field(default=0.0, ge=0)
    dead_time_s: float = Field(default=0.0, ge=0)
    jitter_fwhm_s: float = Field(default=0.0, ge=0)
    thinning: float = Field(default=1.0, gt=0, le=1)


class Scene(_Model):
    exposure_s: float = Field(gt=0)
    resolution_s: float = Field(default=4e-12, gt=0)
    seed: int = 0
    sources: list[SourceSpec] = Field(min_length=1)
    detector: Detector = Detector()
    name: str = ""

    def built_sources(self):
        return [s.build() for s in self.sources]

    def flux(self, t):
        """Incident flux (photons/s) at times t (s), all sources summed."""
        out = 0.0
        for s in self.built_sources():
            out = out + s.flux(t)
        return out

    def lines(self, fmax_hz: float):
        """Incident flux as ``(dc, [(f, a, φ), …])``, lines at equal frequencies merged."""
        dc = 0.0
        acc: dict[float, complex] = {}
        import cmath

        for s in self.built_sources():
            d, ls = s.lines(fmax_hz)
            dc += d
            for f, a, ph in ls:
                acc[f] = acc.get(f, 0) + a * cmath.exp(1j * ph)
        out = sorted((f, abs(z), cmath.phase(z)) for f, z in acc.items())
        return dc, out

    @property
    def jitter_sigma_s(self) -> float:
        return self.detector.jitter_fwhm_s / (2.0 * math.sqrt(2.0 * math.log(2.0)))

    def detected_lines(self, fmax_hz: float):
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

    def detected_flux(self, t):
        """Recorded flux (photons/s) at times t (s) when dead time is negligible."""
        det = self.detector
        sj = self.jitter_sigma_s
        out = 0.0
        for s in self.built_sources():
            out = out + (s.jittered(sj) if sj > 0 else s).flux(t)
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
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise SceneError(f"cannot read scene {str(p)!r}: {exc.strerror}") from None
    try:
        if p.suffix.lower() in (".yaml", ".yml"):
            import yaml

            data = yaml.safe_load(text)
        else:
            data = json.loads(text)
    except Exception as exc:
        raise SceneError(f"scene {str(p)!r} is not valid JSON/YAML: {exc}") from None
    if not isinstance(data, dict):
        raise SceneError(f"scene {str(p)!r} must be a JSON object")
    return scene_from_dict(data)
