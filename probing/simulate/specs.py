"""Source specifications of a scene (pydantic, discriminated by ``type``).

Every spec validates its fields at the door and ``build(exposure_s)`` returns the source
object that knows the flux, its lines and how to sample it (:mod:`.sources`,
:mod:`.modulated`, :mod:`.piecewise`).  Every kind accepts ``delay_s`` (a time shift,
``φ(t − delay)``; for ``pulse_train`` the pulse centre, as before) and ``tof_m`` (a path
length, delay ``tof_m / c``): e.g. the time of flight from a laser to a wall to the SPAD.
The field reference with examples is ``docs/scenes.md``.
"""

from __future__ import annotations

from fractions import Fraction
from typing import Annotated, Literal, Self, Union

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from . import sources as src
from .fluctuating import WanderingSource, drift_source, telegraph_source
from .modulated import Gate, ModulatedSource, RectifiedSine
from .piecewise import PiecewiseSource, moving_disc_frames, projector_source

__all__ = ["SourceSpec", "SOURCE_TYPES"]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class _Spec(_Model):
    delay_s: float = 0.0
    tof_m: float = Field(0.0, ge=0)

    def total_delay(self) -> Fraction:
        return Fraction(self.delay_s) + Fraction(self.tof_m) / src.SPEED_OF_LIGHT_M_S

    def build(self, exposure_s: float = 1.0) -> src.Source:
        return src.delayed(self._build(exposure_s), self.total_delay())

    def _build(self, exposure_s: float) -> src.Source:  # pragma: no cover - abstract
        raise NotImplementedError


class DCSpec(_Spec):
    type: Literal["dc"] = "dc"
    rate_cps: float = Field(ge=0)

    def _build(self, exposure_s: float) -> src.Source:
        return src.DCSource(self.rate_cps)


class Tone(_Model):
    frequency_hz: float = Field(gt=0)
    amplitude_cps: float = Field(ge=0)
    phase_rad: float = 0.0


class SinusoidsSpec(_Spec):
    type: Literal["sinusoids"] = "sinusoids"
    dc_cps: float = Field(ge=0)
    tones: list[Tone] = []

    @model_validator(mode="after")
    def _nonnegative(self) -> Self:
        total = sum(t.amplitude_cps for t in self.tones)
        if total > self.dc_cps * (1 + 1e-12):
            raise ValueError(
                f"sinusoids: amplitudes sum to {total:g} cps, more than dc_cps {self.dc_cps:g}:"
                f" the flux would go negative"
            )
        return self

    def _build(self, exposure_s: float) -> src.Source:
        return src.SinusoidSource(
            self.dc_cps, tuple((t.frequency_hz, t.amplitude_cps, t.phase_rad) for t in self.tones)
        )


class Harmonic(_Model):
    k: int = Field(ge=1)
    amplitude_cps: float = Field(ge=0)
    phase_rad: float = 0.0


class PeriodicSpec(_Spec):
    type: Literal["periodic"] = "periodic"
    fundamental_hz: float = Field(gt=0)
    dc_cps: float = Field(ge=0)
    harmonics: list[Harmonic] = []

    @model_validator(mode="after")
    def _nonnegative(self) -> Self:
        total = sum(h.amplitude_cps for h in self.harmonics)
        if total > self.dc_cps * (1 + 1e-12):
            raise ValueError("periodic: harmonic amplitudes exceed dc_cps (negative flux)")
        return self

    def _build(self, exposure_s: float) -> src.Source:
        return src.PeriodicSource(
            self.fundamental_hz,
            self.dc_cps,
            tuple((h.k, h.amplitude_cps, h.phase_rad) for h in self.harmonics),
        )


class PulseTrainSpec(_Spec):
    type: Literal["pulse_train"] = "pulse_train"
    repetition_hz: float = Field(gt=0)
    fwhm_s: float = Field(gt=0)
    mean_cps: float = Field(ge=0)

    @model_validator(mode="after")
    def _narrow(self) -> Self:
        if self.fwhm_s * 16 / 2.3548 > 1.0 / self.repetition_hz:
            raise ValueError("pulse_train: fwhm_s too wide for the period (need period > 16σ)")
        return self

    def build(self, exposure_s: float = 1.0) -> src.Source:
        delay = self.total_delay()
        return src.PulseTrainSource(self.repetition_hz, self.fwhm_s, self.mean_cps, float(delay))


class GatedSpec(_Spec):
    """Any source × a periodic on/off gate (a two-blade fan chopping light, a shutter)."""

    type: Literal["gated"] = "gated"
    source: SourceSpec
    frequency_hz: float = Field(gt=0)
    duty: float = Field(gt=0, le=1)
    phase_rad: float = 0.0
    edge_s: float = Field(0.0, ge=0)
    line_harmonics: int = Field(256, ge=0, le=100_000)
    invert: bool = False

    @model_validator(mode="after")
    def _edges(self) -> Self:
        w = self.edge_s * self.frequency_hz
        if self.duty < 1 and w > min(self.duty, 1 - self.duty) + 1e-12:
            raise ValueError("gated: edge_s longer than the on or off time")
        return self

    def gate(self) -> Gate:
        g = Gate(self.frequency_hz, self.duty, self.phase_rad, self.edge_s)
        return g.complement() if self.invert and self.duty < 1 else g

    def _build(self, exposure_s: float) -> src.Source:
        return ModulatedSource(self.source.build(exposure_s), self.gate(), self.line_harmonics)


class BulbSpec(_Spec):
    """A lamp on rectified mains: flicker at twice ``mains_hz`` with a |sin| waveform.

    ``φ(t) = mean_cps · (1 − m + m·(π/2)|sin(2π·mains·t + phase)|)`` with ``m =
    modulation`` (1: the full rectified sine of an unfiltered bulb; CFLs on magnetic
    ballasts ~0.3–0.8, incandescent ~0.05–0.3).
    """

    type: Literal["bulb"] = "bulb"
    mean_cps: float = Field(ge=0)
    mains_hz: float = Field(60.0, gt=0)
    modulation: float = Field(1.0, ge=0, le=1)
    phase_rad: float = 0.0
    line_harmonics: int = Field(64, ge=0, le=100_000)

    def modulator(self) -> RectifiedSine:
        return RectifiedSine(2 * self.mains_hz, self.modulation, self.phase_rad)

    def _build(self, exposure_s: float) -> src.Source:
        m = self.modulator()
        return ModulatedSource(src.DCSource(self.mean_cps * m.norm), m, self.line_harmonics)


class BallastSpec(_Spec):
    """A lamp on an electronic ballast: ripple at ``ripple_hz`` (tens of kHz, twice the
    ballast drive) of relative depth ``ripple_depth``, optionally on a residual rectified
    mains envelope of depth ``mains_modulation`` (0: none)."""

    type: Literal["ballast"] = "ballast"
    mean_cps: float = Field(ge=0)
    ripple_hz: float = Field(gt=0)
    ripple_depth: float = Field(0.2, ge=0, le=1)
    ripple_phase_rad: float = 0.0
    mains_hz: float = Field(60.0, gt=0)
    mains_modulation: float = Field(0.0, ge=0, le=1)
    phase_rad: float = 0.0
    line_harmonics: int = Field(64, ge=0, le=100_000)

    def _build(self, exposure_s: float) -> src.Source:
        m = RectifiedSine(2 * self.mains_hz, self.mains_modulation, self.phase_rad)
        dc = self.mean_cps * m.norm
        ripple = src.SinusoidSource(
            dc, ((self.ripple_hz, dc * self.ripple_depth, self.ripple_phase_rad),)
        )
        if self.mains_modulation == 0:
            return ripple
        return ModulatedSource(ripple, m, self.line_harmonics)


class LedPwmSpec(_Spec):
    """An LED dimmed by pulse-width modulation: on at ``mean_cps / duty`` for a fraction
    ``duty`` of each ``pwm_hz`` period (edges ``edge_s``)."""

    type: Literal["led_pwm"] = "led_pwm"
    mean_cps: float = Field(ge=0)
    pwm_hz: float = Field(gt=0)
    duty: float = Field(gt=0, le=1)
    phase_rad: float = 0.0
    edge_s: float = Field(0.0, ge=0)
    line_harmonics: int = Field(256, ge=0, le=100_000)

    @model_validator(mode="after")
    def _edges(self) -> Self:
        w = self.edge_s * self.pwm_hz
        if self.duty < 1 and w > min(self.duty, 1 - self.duty) + 1e-12:
            raise ValueError("led_pwm: edge_s longer than the on or off time")
        return self

    def _build(self, exposure_s: float) -> src.Source:
        g = Gate(self.pwm_hz, self.duty, self.phase_rad, self.edge_s)
        return ModulatedSource(src.DCSource(self.mean_cps / self.duty), g, self.line_harmonics)


class SampledSpec(_Spec):
    """An arbitrary flux from samples, over a period (repeating) or over the exposure.

    ``values_cps[i]`` is the flux of the i-th of N equal intervals (``interpolation:
    "constant"``) or at the i-th of N equally spaced knots joined by straight lines
    (``"linear"``; periodic: the last knot joins back to the first; over the exposure: the
    N knots span [0, exposure]).  ``period_s`` makes it periodic; without it the samples
    cover the exposure.
    """

    type: Literal["sampled"] = "sampled"
    values_cps: list[Annotated[float, Field(ge=0)]] = Field(min_length=1)
    interpolation: Literal["constant", "linear"] = "constant"
    period_s: float | None = Field(None, gt=0)

    @model_validator(mode="after")
    def _enough(self) -> Self:
        if self.interpolation == "linear" and self.period_s is None and len(self.values_cps) < 2:
            raise ValueError("sampled: linear interpolation over the exposure needs 2+ values")
        return self

    def _build(self, exposure_s: float) -> src.Source:
        v = np.asarray(self.values_cps, dtype=np.float64)
        n = v.size
        if self.period_s is not None:
            knots = np.arange(n + 1) * (self.period_s / n)
            knots[-1] = self.period_s
            if self.interpolation == "linear":
                v = np.concatenate([v, v[:1]])
            return PiecewiseSource(knots, v, self.interpolation == "linear", True)
        if self.interpolation == "linear":
            knots = np.linspace(0.0, exposure_s, n)
        else:
            knots = np.arange(n + 1) * (exposure_s / n)
            knots[-1] = exposure_s
        return PiecewiseSource(knots, v, self.interpolation == "linear", False)


class VideoPattern(_Model):
    """A procedural video: a bright disc circling on a dim background."""

    kind: Literal["moving_disc"] = "moving_disc"
    width: int = Field(64, ge=1, le=4096)
    height: int = Field(36, ge=1, le=4096)
    n_frames: int = Field(30, ge=1, le=10_000)
    radius_px: float = Field(5.0, gt=0)
    background: float = Field(0.05, ge=0)
    orbit_px: float | None = Field(None, ge=0)

    def frames(self) -> np.ndarray:
        return moving_disc_frames(
            self.width, self.height, self.n_frames, self.radius_px, self.background, self.orbit_px
        )


class ProjectorSpec(_Spec):
    """A raster-scanning laser projector playing video (seed G.3.1): each pixel lit for
    ``slot_s`` in raster order, blanking after each row and frame; the video loops."""

    type: Literal["projector"] = "projector"
    mean_cps: float = Field(gt=0)
    slot_s: float = Field(36.17e-9, gt=0)
    line_retrace_s: float = Field(0.0, ge=0)
    frame_retrace_s: float = Field(0.0, ge=0)
    black_cps: float = Field(0.0, ge=0)
    frames: list[list[list[Annotated[float, Field(ge=0)]]]] | None = None
    pattern: VideoPattern | None = None
    loop: bool = True

    @model_validator(mode="after")
    def _one_video(self) -> Self:
        if (self.frames is None) == (self.pattern is None):
            raise ValueError("projector: give exactly one of 'frames' or 'pattern'")
        if self.frames is not None:
            widths = {len(r) for f in self.frames for r in f}
            heights = {len(f) for f in self.frames}
            if len(widths) != 1 or len(heights) != 1 or 0 in widths | heights:
                raise ValueError("projector: frames must be equal-sized, non-empty 2-D arrays")
        return self

    def video(self) -> np.ndarray:
        return (
            self.pattern.frames()
            if self.pattern is not None
            else np.asarray(self.frames, dtype=np.float64)
        )

    def frame_period_s(self) -> float:
        v = self.video()
        _, h, w = v.shape
        return h * (w * self.slot_s + self.line_retrace_s) + self.frame_retrace_s

    def _build(self, exposure_s: float) -> src.Source:
        return projector_source(
            self.video(),
            slot_s=self.slot_s,
            line_retrace_s=self.line_retrace_s,
            frame_retrace_s=self.frame_retrace_s,
            mean_cps=self.mean_cps,
            black_cps=self.black_cps,
            loop=self.loop,
        )


class TelegraphSpec(_Spec):
    """A blinking emitter: random-telegraph on/off flux with exponential dwell times, drawn
    once from ``seed`` (the switching sequence is part of the scene, not of the photons)."""

    type: Literal["telegraph"] = "telegraph"
    on_cps: float = Field(ge=0)
    off_cps: float = Field(0.0, ge=0)
    mean_on_s: float = Field(gt=0)
    mean_off_s: float = Field(gt=0)
    seed: int = 0

    def _build(self, exposure_s: float) -> src.Source:
        return telegraph_source(
            exposure_s, self.on_cps, self.off_cps, self.mean_on_s, self.mean_off_s, self.seed
        )


class _DriftFields(_Model):
    depth: float = Field(0.3, ge=0)
    exponent: float = Field(1.0, ge=0, le=4)
    fmin_hz: float = Field(0.0, ge=0)
    fmax_hz: float = Field(gt=0)
    knots: int = Field(2048, ge=2, le=10_000_000)
    seed: int = 0


class DriftSpec(_Spec, _DriftFields):
    """Slow 1/f^β drift of a steady source: ``mean·(1 + depth·x(t))``, clipped at 0, ``x``
    a unit-rms Gaussian process with PSD ∝ f^{−β} on ``[fmin_hz, fmax_hz]``, linear between
    ``knots`` equally spaced knots over the exposure."""

    type: Literal["drift"] = "drift"
    mean_cps: float = Field(gt=0)

    def _build(self, exposure_s: float) -> src.Source:
        return drift_source(
            exposure_s,
            self.mean_cps,
            self.depth,
            self.exponent,
            self.fmin_hz,
            self.fmax_hz,
            self.knots,
            self.seed,
        )


class WanderingSpec(_Spec, _DriftFields):
    """Any source whose power wanders: ``source × e(t)``, ``e`` a drift envelope of mean 1
    (the fields of ``drift``), e.g. a pulsed laser with slow power fluctuations."""

    type: Literal["wandering"] = "wandering"
    source: SourceSpec

    def _build(self, exposure_s: float) -> src.Source:
        env = drift_source(
            exposure_s,
            1.0,
            self.depth,
            self.exponent,
            self.fmin_hz,
            self.fmax_hz,
            self.knots,
            self.seed,
        )
        return WanderingSource(self.source.build(exposure_s), env)


SourceSpec = Annotated[
    Union[
        DCSpec,
        SinusoidsSpec,
        PeriodicSpec,
        PulseTrainSpec,
        GatedSpec,
        BulbSpec,
        BallastSpec,
        LedPwmSpec,
        SampledSpec,
        ProjectorSpec,
        TelegraphSpec,
        DriftSpec,
        WanderingSpec,
    ],
    Field(discriminator="type"),
]
GatedSpec.model_rebuild()
WanderingSpec.model_rebuild()

SOURCE_TYPES = (
    "dc",
    "sinusoids",
    "periodic",
    "pulse_train",
    "gated",
    "bulb",
    "ballast",
    "led_pwm",
    "sampled",
    "projector",
    "telegraph",
    "drift",
    "wandering",
)
