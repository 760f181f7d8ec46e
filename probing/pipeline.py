"""One processing pipeline: a typed probe request and the one function that runs it.

``fluxprobe probe`` and every probe job of the daemon build a :class:`ProbeRequest` and
call :func:`run_probe` on a :class:`~probing.stream.Stream` (for a scan: once per pixel,
through :func:`fluxprobe.storage.pipeline.probe_dataset`), so for the same stream and
parameters their RESULT.json dicts are equal by construction.

A request is exactly one of four kinds (:attr:`ProbeRequest.mode`):

``"bands"``
    explicit bands ``FMIN:FMAX[:STEP][@WINDOW]`` → :func:`probing.scan.fluxrec`;
``"exhaustive"``
    ``fmax_hz`` with ``exhaustive`` → the one band ``0:fmax_hz``, likewise;
``"adaptive"``
    ``fmax_hz`` alone → :func:`probing.adaptive.adaptive_fluxrec`; a stream too sparse for
    the adaptive coarse pass (fewer than :data:`MIN_COARSE_TIMESTAMPS` timestamps in its
    window, e.g. a dim pixel of a short-dwell scan) is scanned exhaustively up to
    ``fmax_hz`` instead, and its ``adaptive`` block says so (``"mode": "exhaustive"``);
``"frequencies"``
    known frequencies (oracle probing) → :func:`probing.scan.oracle_result`.

A stream without photons but of known exposure (a dark measurement) is answered without
probing: ``dc = 0``, no components, no bands, and one line in ``warnings``:
:func:`empty_result`.  The engines themselves refuse such a stream.

``dead_time_s`` (non-paralyzable dead time) is passed into the engine (bands, exhaustive,
frequencies), so that bands use the Algorithm 1 grid, the CFAR threshold accounts for the
renewal statistics, and dc and amplitudes describe the incident flux.  An adaptive plan is
not compensated (its stages probe different windows): the request is refused.

Validation lives here, once (:meth:`ProbeRequest.validate` for the request alone,
:meth:`ProbeRequest.check` against a stream's tick and exposure); its messages name the
parameters the way the caller spells them (``names="cli"``: ``--band``; ``"api"``:
``bands``).

Progress.  ``progress(done, total)`` covers the whole run, not only the scan:
:func:`~probing.scan.fluxrec` counts each band's fit (and the dead-time solve) as a share
of its frequencies; an adaptive run reports every stage in
:data:`probing.adaptive.PROGRESS_UNITS` (coarse pass, refinement, combs) and reaches the
total when the plan is done; ``done`` never decreases and the last call has
``done == total``.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from fractions import Fraction
from typing import TYPE_CHECKING, Any, TypedDict

import numpy as np

from fluxprobe.errors import AliasingError, InputError, PlanError

from .adaptive import AdaptivePlan, adaptive_fluxrec
from .nufft import NufftSettings
from .opencl import require_available as require_opencl
from .plan import (
    DEFAULT_STEP_FACTOR,
    BandSpec,
    check_window_photons,
    parse_band,
    resolve_bands,
    sparse_window_error,
)
from .stream import Stream

if TYPE_CHECKING:
    from .parallel import Executor

#: progress(done, total) of a run
_Progress = Callable[[int, int], None]


class _RunKw(TypedDict):
    """The keywords :func:`run_probe` hands on to ``_run_adaptive`` and ``_run_bands``."""

    executor: Executor | None
    progress: _Progress | None
    should_stop: Callable[[], bool] | None


__all__ = [
    "ENGINES",
    "MIN_COARSE_TIMESTAMPS",
    "ProbeRequest",
    "empty_result",
    "parse_frequency_list",
    "run_probe",
]

log = logging.getLogger(__name__)

ENGINES = ("auto", "direct", "nufft", "opencl")
PRECISIONS = ("float64", "float32")
#: adaptive_fluxrec's own floor: its coarse window must hold this many timestamps
MIN_COARSE_TIMESTAMPS = 50
#: adaptive_fluxrec's default coarse-pass size (frequencies)
_COARSE_MAX = 2e8

_MESSAGES = {
    "cli": {
        "none": "give at least one --band FMIN:FMAX[:STEP][@WINDOW], --fmax HZ or --frequencies",
        "several": "--band, --fmax and --frequencies are exclusive",
        "exhaustive": "--exhaustive needs --fmax HZ",
        "dead_adaptive": "--dead-time needs explicit --band or --fmax --exhaustive",
        "alpha": "--alpha must be in (0, 1)",
        "dead": "--dead-time must be a positive number of seconds",
        "eps": "--eps must be positive",
        "precision": "--precision must be float64 or float32",
        "engine": "--engine must be one of " + ", ".join(ENGINES),
        "opencl": "--engine opencl",
        "fmax": "--fmax must be a positive number of Hz",
        "maxf": "--max-frequencies must be a positive whole number",
        "freqs": "--frequencies",
    },
    "api": {
        "none": "give either bands (e.g. '3e6:10e9@0.1'), frequencies_hz or fmax_hz",
        "several": "give either bands (e.g. '3e6:10e9@0.1'), frequencies_hz or fmax_hz, "
        "not several",
        "exhaustive": "exhaustive needs fmax_hz",
        "dead_adaptive": "dead_time_s needs explicit bands or exhaustive with fmax_hz "
        "(an adaptive plan's stages are not compensated)",
        "alpha": "alpha must be in (0, 1)",
        "dead": "dead_time_s must be a positive number of seconds",
        "eps": "eps must be positive",
        "precision": "precision must be float64 or float32",
        "engine": "engine must be one of " + ", ".join(ENGINES),
        "opencl": "engine opencl",
        "fmax": "fmax_hz must be a positive number of Hz",
        "maxf": "max_frequencies must be a positive whole number",
        "freqs": "frequencies_hz",
    },
}


def parse_frequency_list(
    text: str, *, what: str = "frequencies", numbered: bool = True
) -> tuple[float, ...]:
    """Frequencies (Hz) from a comma list (``"1234.5,50e3"``) or the lines of a file's text
    (``#`` starts a comment; commas also separate values on a line).

    ``what`` names the source in errors (a file name: with ``numbered``, the line too).

    Raises
    ------
    InputError
        A value that is not a number or no value at all.
    """
    vals: list[float] = []
    lines = str(text).splitlines()
    for i, line in enumerate(lines, 1):
        for s in line.split("#", 1)[0].split(","):
            s = s.strip()
            if not s:
                continue
            try:
                vals.append(float(s))
            except ValueError:
                where = f"{what}:{i}" if numbered else what
                raise InputError(f"{where}: not a frequency: {s!r}") from None
    if not vals:
        raise InputError(f"{what}: no frequencies")
    return tuple(vals)


@dataclass(frozen=True)
class ProbeRequest:
    """What to compute from a photon stream (see the module docstring).

    Attributes
    ----------
    bands : tuple of str
        ``FMIN:FMAX[:STEP][@WINDOW]`` (Hz, seconds).
    fmax_hz : float, optional
        Adaptive plan up to this frequency (Hz); with ``exhaustive`` the band ``0:fmax_hz``.
    exhaustive : bool
    frequencies_hz : tuple of float, optional
        Known frequencies (Hz), probed in order (oracle).
    alpha : float, optional
        CFAR false-alarm probability per frequency (default ``1/#freqs`` per band).
    dead_time_s : float, optional
        Non-paralyzable dead time (s) to compensate.
    eps : float
        NUFFT tolerance.
    engine : {"auto", "direct", "nufft", "opencl"}
    precision : {"float64", "float32"}
        Detection pass of the NUFFT band scans: ``float32`` (default) is the single-precision
        tier (:mod:`probing.nufft32`: candidates within its margin of the threshold are
        re-tested in double, so the detections are the double scan's); ``float64`` computes
        every sub-band in double.
    max_frequencies : int, optional
        Refuse plans with more frequencies (per stream).
    allow_aliasing : bool
        Permit frequencies above 1/(2Q) (Proposition 2).
    """

    bands: tuple[str, ...] = ()
    fmax_hz: float | None = None
    exhaustive: bool = False
    frequencies_hz: tuple[float, ...] | None = None
    alpha: float | None = None
    dead_time_s: float | None = None
    eps: float = 1e-9
    engine: str = "auto"
    precision: str = "float32"
    max_frequencies: int | None = None
    allow_aliasing: bool = False
    _specs: tuple[BandSpec, ...] = field(default=(), repr=False, compare=False)

    @classmethod
    def build(cls, *, names: str = "api", **fields: Any) -> ProbeRequest:
        """A validated request from keyword fields (``None`` and empty values are unset).

        Raises
        ------
        InputError, PlanError
            One line naming the problem, in the caller's vocabulary (``names``).
        """
        kw = {k: v for k, v in fields.items() if v is not None}
        if "bands" in kw:
            kw["bands"] = tuple(str(b) for b in kw["bands"])
        if "frequencies_hz" in kw:
            kw["frequencies_hz"] = tuple(float(f) for f in kw["frequencies_hz"]) or None
        if kw.get("max_frequencies") is not None:
            m = kw["max_frequencies"]
            if not (isinstance(m, (int, float)) and math.isfinite(m) and m >= 1):
                raise InputError(_MESSAGES[names]["maxf"])
            kw["max_frequencies"] = int(m)
        return cls(**kw).validate(names=names)

    @property
    def mode(self) -> str:
        """``"bands"``, ``"exhaustive"``, ``"adaptive"`` or ``"frequencies"``."""
        if self.bands:
            return "bands"
        if self.frequencies_hz:
            return "frequencies"
        return "exhaustive" if self.exhaustive else "adaptive"

    def validate(self, *, names: str = "api") -> ProbeRequest:
        """Check the request on its own; returns it with its bands parsed.

        Raises
        ------
        InputError, PlanError
        """
        msg = _MESSAGES[names]
        given = sum(map(bool, (self.bands, self.frequencies_hz, self.fmax_hz is not None)))
        if given == 0:
            raise InputError(msg["none"])
        if given > 1:
            raise InputError(msg["several"])
        if self.fmax_hz is not None and not (math.isfinite(self.fmax_hz) and self.fmax_hz > 0):
            raise InputError(msg["fmax"])
        if self.exhaustive and self.fmax_hz is None:
            raise InputError(msg["exhaustive"])
        if self.alpha is not None and not 0.0 < self.alpha < 1.0:
            raise InputError(msg["alpha"])
        if self.dead_time_s is not None and not (
            math.isfinite(self.dead_time_s) and self.dead_time_s > 0
        ):
            raise InputError(msg["dead"])
        if self.dead_time_s and self.mode == "adaptive":
            raise InputError(msg["dead_adaptive"])
        if not (math.isfinite(self.eps) and self.eps > 0):
            raise InputError(msg["eps"])
        if self.engine not in ENGINES:
            raise InputError(msg["engine"])
        if self.engine == "opencl":  # refused here, not after minutes in a worker
            require_opencl(msg["opencl"])
        if self.precision not in PRECISIONS:
            raise InputError(msg["precision"])
        if self.frequencies_hz:
            f = np.asarray(self.frequencies_hz, dtype=np.float64)
            bad = np.flatnonzero(~np.isfinite(f) | (f < 0))
            if bad.size:
                i = int(bad[0])
                raise InputError(
                    f"{msg['freqs']}: frequency at index {i} is not a finite number ≥ 0: {f[i]!r}"
                )
        if self.mode == "exhaustive":
            specs: tuple[BandSpec, ...] = (BandSpec(0.0, self.required_fmax_hz(), None, None),)
        else:
            specs = tuple(parse_band(b) for b in self.bands)
        return dataclasses.replace(self, _specs=specs)

    def required_fmax_hz(self) -> float:
        """``fmax_hz`` of an adaptive or exhaustive request (:meth:`validate` refuses one
        without it)."""
        if self.fmax_hz is None:
            raise InputError(_MESSAGES["api"]["none"])
        return float(self.fmax_hz)

    def band_specs(self) -> list[BandSpec]:
        """The bands to scan (``bands`` parsed, or ``0:fmax_hz`` when exhaustive)."""
        if self.mode in ("bands", "exhaustive") and not self._specs:
            return list(self.validate()._specs)
        return list(self._specs)

    def check(self, resolution_s: float, exposure_s: float, n_photons: int | None = None) -> int:
        """Check the request against a stream's tick and exposure; frequencies it probes.

        With ``n_photons`` (the stream's photon count) a band on a window shorter than the
        stream is refused when, at the stream's mean rate, its window would hold too few
        photons for a CFAR threshold below the dc (:func:`probing.plan.sparse_window_error`;
        :func:`run_probe` checks the window's actual photons again).

        Returns the number of frequencies of the plan per stream (for an adaptive plan an
        upper estimate: coarse pass, low band, refinement and combs, never more than the
        exhaustive count).

        Raises
        ------
        AliasingError
            A frequency above 1/(2Q) without ``allow_aliasing``.
        InputError, PlanError
        """
        q, w = float(resolution_s), float(exposure_s)
        nyq = 1.0 / (2.0 * q)
        mode = self.mode
        if mode == "frequencies":
            f = np.asarray(self.frequencies_hz, dtype=np.float64)
            if not self.allow_aliasing and np.any(f > nyq):
                i = int(np.flatnonzero(f > nyq)[0])
                raise AliasingError(
                    f"frequency {f[i]:.6g} Hz (index {i}) exceeds the Nyquist limit "
                    f"1/(2Q) = {nyq:.6g} Hz (Proposition 2)"
                )
            return int(f.size)
        step_factor = Fraction(1) if self.dead_time_s else DEFAULT_STEP_FACTOR
        if mode == "adaptive":
            fmax = self.required_fmax_hz()
            if fmax > nyq and not self.allow_aliasing:
                raise AliasingError(
                    f"fmax {fmax:.6g} Hz exceeds the Nyquist limit 1/(2Q) = "
                    f"{nyq:.6g} Hz (Proposition 2)"
                )
            exhaustive = fmax * w / float(DEFAULT_STEP_FACTOR)
            return int(min(exhaustive, _COARSE_MAX + min(5e7, 0.02 * exhaustive) + 1e7))
        n = 0
        for spec in self.band_specs():
            if spec.fmax_hz > nyq and not self.allow_aliasing:
                raise AliasingError(
                    f"band {spec}: FMAX {spec.fmax_hz:.6g} Hz exceeds the Nyquist limit "
                    f"1/(2Q) = {nyq:.6g} Hz (Proposition 2)"
                )
            win = min(spec.window_s or w, w)
            step = spec.step_hz or float(step_factor) / win
            count = int((spec.fmax_hz - spec.fmin_hz) // step) + 1
            n += count
            if n_photons is not None and win < w:
                a = self.alpha if self.alpha is not None else 1.0 / max(count, 2)
                msg = sparse_window_error(
                    spec,
                    win,
                    n_photons * win / w,
                    a,
                    n_photons / w,
                    alpha_per_band=self.alpha is None,
                    expected=True,
                )
                if msg:
                    raise PlanError(msg)
        return n

    def to_dict(self) -> dict:
        """The request as JSON-ready fields (what a job's task receives)."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name[0] != "_"}
        d["bands"] = list(self.bands)
        if self.frequencies_hz is not None:
            d["frequencies_hz"] = list(self.frequencies_hz)
        return d

    @classmethod
    def from_dict(cls, data: Mapping) -> ProbeRequest:
        """Inverse of :meth:`to_dict` (validated)."""
        known = {f.name for f in dataclasses.fields(cls) if f.name[0] != "_"}
        return cls.build(**{k: v for k, v in data.items() if k in known})


def _sparse_for_adaptive(stream: Stream, fmax_hz: float) -> int | None:
    """Timestamps in the adaptive coarse window when fewer than the adaptive floor, else
    None (the window is :func:`~probing.adaptive.adaptive_fluxrec`'s default: W/10, or
    shorter so that the coarse pass has at most 2·10⁸ frequencies)."""
    w = stream.exposure_s
    wc = min(w / 10.0, float(DEFAULT_STEP_FACTOR) * _COARSE_MAX / fmax_hz, w)
    n = stream.searchsorted(math.ceil(wc / stream.resolution_s - 1e-9))
    return n if n < MIN_COARSE_TIMESTAMPS else None


def empty_result(stream: Stream) -> dict:
    """RESULT.json of a stream without photons: ``dc = 0``, no components, no bands.

    Nothing is probed (every ``p_f`` of an empty stream is exactly 0, and the CFAR
    threshold, proportional to √N, is 0 too: a scan would "detect" every frequency).  The
    result carries one line in ``warnings`` and ``method: "none"``; the dead-time block
    says it was not applied (no photon, no dead interval).
    """
    from .scan import base_result  # deferred: heavy (pulls finufft)

    msg = (
        f"no photons in the {stream.exposure_s:.6g} s exposure: dc = 0, no components "
        "(nothing was probed)"
    )
    log.info("%s", msg)  # the caller shows ``warnings`` (the CLI: one line on stderr)
    return {
        **base_result(stream),
        "dc": 0.0,
        "components": [],
        "bands": [],
        "runtime_seconds": 0.0,
        "method": "none",
        "dead_time": {"applied": False},
        "warnings": [msg],
    }


def run_probe(
    stream: Stream,
    request: ProbeRequest,
    *,
    executor: Executor | None = None,
    progress: Callable[[int, int], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> dict:
    """Run a probe request on one stream: the RESULT.json dict of ``fluxprobe probe``.

    Parameters
    ----------
    stream : Stream
    request : ProbeRequest
    executor : probing.parallel executor, optional
        Where band chunks run (default: threads in this process).  Results do not depend
        on it.
    progress : callable(done, total), optional
        Progress of the whole run (scan, fit, compensation); monotone, ends at the total.
    should_stop : callable() -> bool, optional
        Polled between sub-bands; True raises :class:`~fluxprobe.errors.Cancelled`.

    Returns
    -------
    dict
        ``exposure``, ``resolution``, ``n_timestamps``, ``dc``, ``components`` (frequency
        Hz, amplitude photons/s, phase rad, …), ``bands``, ``runtime_seconds``, ``engine``,
        ``method``, ``dead_time``; ``adaptive`` for adaptive requests; ``warnings`` (lines)
        when there is something the caller must be told (a stream without photons:
        :func:`empty_result`).

    Raises
    ------
    InputError, PlanError, AliasingError
        A malformed request or one that does not fit the stream.
    Cancelled
        ``should_stop`` said so.
    """
    request = request.validate()
    request.check(stream.resolution_s, stream.exposure_s)
    if stream.n == 0:
        if progress is not None:
            progress(1, 1)
        return empty_result(stream)
    mode = request.mode
    if mode == "bands":  # the windows' actual photons (plan module docstring); the
        # shortest window that would do is found on the stream itself
        check_window_photons(
            resolve_bands(
                stream,
                request.band_specs(),
                alpha=request.alpha,
                allow_aliasing=request.allow_aliasing,
                step_factor=Fraction(1) if request.dead_time_s else DEFAULT_STEP_FACTOR,
            ),
            stream,
            alpha_fixed=request.alpha is not None,
        )
    if mode == "frequencies":
        return _run_oracle(stream, request, progress)
    run: _RunKw = {"executor": executor, "progress": progress, "should_stop": should_stop}
    if mode == "adaptive":
        sparse = _sparse_for_adaptive(stream, request.required_fmax_hz())
        if sparse is None:
            return _run_adaptive(stream, request, **run)
        out = _run_bands(
            stream, request, [BandSpec(0.0, request.required_fmax_hz(), None, None)], **run
        )
        out["adaptive"] = {
            "mode": "exhaustive",
            "fmax": request.required_fmax_hz(),
            "reason": f"the adaptive coarse window holds {sparse} timestamps (fewer than "
            f"{MIN_COARSE_TIMESTAMPS}): scanned 0..fmax exhaustively instead",
        }
        out["adaptive"]["summary"] = out["adaptive"]["reason"]
        return out
    return _run_bands(stream, request, request.band_specs(), **run)


def _settings(request: ProbeRequest) -> NufftSettings:
    return NufftSettings(eps=request.eps, precision=request.precision)


def _run_oracle(stream: Stream, request: ProbeRequest, progress: _Progress | None) -> dict:
    """Known frequencies: :func:`probing.scan.oracle_result`."""
    from .scan import oracle_result  # deferred: heavy (pulls finufft)

    assert request.frequencies_hz is not None  # its mode says so
    n = len(request.frequencies_hz)
    if progress is not None:
        progress(0, n)
    out = oracle_result(
        stream,
        np.asarray(request.frequencies_hz, dtype=np.float64),
        allow_aliasing=request.allow_aliasing,
        dead_time_s=request.dead_time_s,
    )
    if progress is not None:
        progress(n, n)
    return out


def _run_adaptive(
    stream: Stream,
    request: ProbeRequest,
    *,
    executor: Executor | None,
    progress: _Progress | None,
    should_stop: Callable[[], bool] | None,
) -> dict:
    """An adaptive plan: :func:`probing.adaptive.adaptive_fluxrec`."""
    res = adaptive_fluxrec(
        stream,
        request.required_fmax_hz(),
        AdaptivePlan(alpha=request.alpha, allow_aliasing=request.allow_aliasing),
        settings=_settings(request),
        executor=executor,
        progress=progress,  # every stage, in adaptive's own units
        should_stop=should_stop,
    )
    out = res.to_dict()
    out["adaptive"] = res.engine["adaptive"]
    return out


def _run_bands(
    stream: Stream,
    request: ProbeRequest,
    specs: list[BandSpec],
    *,
    executor: Executor | None,
    progress: _Progress | None,
    should_stop: Callable[[], bool] | None,
) -> dict:
    """Explicit or exhaustive bands: :func:`probing.scan.fluxrec`."""
    from .scan import fluxrec  # deferred: heavy (pulls finufft)

    res = fluxrec(
        stream,
        specs,
        alpha=request.alpha,
        settings=_settings(request),
        engine=request.engine,
        executor=executor,
        allow_aliasing=request.allow_aliasing,
        max_frequencies=request.max_frequencies,
        progress=progress,
        should_stop=should_stop,
        dead_time_s=request.dead_time_s,
    )
    return res.to_dict()
