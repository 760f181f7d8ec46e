"""What a user is shown: a flux that light could make (DESIGN.md, "What a user is shown").

The components of a result are unbiased estimates (:mod:`probing.components`); their plain
sum — the *sharp* reconstruction — is the band-limited flux, and a band limit rings: a
15–30 ps pulse probed to 5 GHz is a sinc that dips to −0.19 of its peak.  The flux shown
is instead a sum under a **non-negative kernel**.  The photons form a non-negative measure
μ and the probed values are its Fourier coefficients, so

    ``dc + Σ_{1≤|k|≤K} w_k p_k e^{2πikx} = ∫ F(x − u) dμ(u) ≥ 0``

whenever ``w`` are the Fourier coefficients of a non-negative kernel ``F`` (Fejér's
triangle ``w_k = 1 − k/(K+1)``, or Jackson's, its square) and the sum runs over *all*
coefficients up to K.  Two places of a result are such series:

* **a comb** (a pulse train): its harmonics ``p(h·f0)`` are the Fourier series of the
  photons folded on the period 1/f0.  The comb is completed — every harmonic 1…K that no
  component holds is probed (:func:`complete_comb`) — and tapered.  The degree chosen is
  the sharpest that the comb needs: the plain sum when it does not dip below zero beyond
  its noise (a scene of tones or well-separated lines is never blurred), else Fejér at
  4K, 2K, then K (non-negative by construction once complete), then Jackson at K
  (:func:`choose_comb_kernel`; measured over one period at several times of the window);
* **the low band** (a band from DC: blinking, drift): its continuum is replaced by the
  Fejér series of *every* coefficient ``m/W``, ``1 ≤ m ≤ K``, of the photons
  (:func:`low_band_kde`, a kernel density estimate at the continuum's own resolution
  W/K, K = :func:`continuum_extent`); its lines stay as fitted, their lobes removed from
  the series, unless the sum with them dips below zero beyond its noise, when they are left
  in the series (tapered with it).

* **a comb whose power wanders** (sidebands), beside a low band: shown as the product of
  the low band's complete series (its envelope, ≥ 0) and the comb's complete Fejér fold
  (its mean pulse shape, ≥ 0) — see :func:`build_display`.

Isolated lines and everything else keep weight 1.  Nothing is clipped; the mean over the
window is unchanged (every weight multiplies a term of zero mean over the window, or a
line, unchanged).  The unbiased components stay as they are in RESULT.json; the display
is recorded beside them (:func:`display_record`): the kernel of every group with its
degree, the weight of every component, the completion terms, the noise.

Noise.  A term ``2 Re(w C e^{2πift})`` whose coefficient has variance ``σ² = N/W²``
(Proposition 4; times the band's noise scale behind a dead time) adds ``2w²σ²`` to the
variance of the sum (the terms on one window's grid are uncorrelated).  That white
variance is the flux's noise where the flux is at its mean; pointwise, a Poisson
measure's kernel estimate has variance ``∫φ(u)k(t−u)²du ≈ φ(t)∫k²``, so the shown sd is
``sqrt(white · max(φ_shown(t), 0)/dc)`` (:func:`pointwise_sd`; it over-states the noise in
the tails of a pulse, where ``k²`` falls faster than ``k``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "KERNELS",
    "Comb",
    "choose_comb_kernel",
    "complete_comb",
    "continuum_extent",
    "find_combs",
    "kernel_weights",
    "low_band_kde",
    "pointwise_sd",
    "smoothing_weights",
    "timescale_windows",
    "Display",
    "LowGroup",
    "build_display",
    "display_of_result",
    "membership_tolerance",
    "shown_timescales",
    "lattice_weights",
]

#: The kernels a display may use (``"sharp"``: weights 1, the plain sum).
KERNELS = ("fejer", "jackson", "sharp")


def kernel_weights(k, degree: int, kind: str = "fejer") -> np.ndarray:
    """Fourier weights ``w_k`` of a non-negative kernel of degree ``degree``.

    Parameters
    ----------
    k : int[...] or float[...]
        Harmonic (or grid) numbers ≥ 0; ``|k| > degree`` gets 0.
    degree : int
        K: the last non-zero weight.
    kind : {"fejer", "jackson", "sharp"}
        Fejér ``1 − |k|/(K+1)``; Jackson: the normalised square of Fejér's kernel of
        degree ``⌊K/2⌋`` (its coefficients the triangle convolved with itself, still a
        non-negative kernel, sharper tails, wider centre); sharp: 1 for ``|k| ≤ K``.
    """
    kk = np.abs(np.asarray(k, dtype=np.float64))
    big_k = int(degree)
    if kind == "sharp":
        return (kk <= big_k).astype(np.float64)
    if kind == "fejer":
        return np.clip(1.0 - kk / (big_k + 1.0), 0.0, 1.0)
    if kind == "jackson":
        n = big_k // 2 + 1
        j = np.arange(-(n - 1), n)
        tri = 1.0 - np.abs(j) / n
        c = np.convolve(tri, tri)
        mid = c.size // 2
        c = c / c[mid]
        idx = np.rint(kk).astype(np.int64)
        out = np.zeros(kk.shape)
        ok = idx <= mid
        out[ok] = c[mid + idx[ok]]
        return out
    raise ValueError(f"unknown kernel {kind!r}; use one of {KERNELS}")


def smoothing_weights(f_hz, cutoff_hz: float) -> np.ndarray:
    """A timescale's anti-aliasing as a non-negative kernel: ``max(0, 1 − f/f_c)``.

    The Fourier transform of ``f_c·sinc²(f_c·t)`` (≥ 0): smoothing a non-negative flux
    with it keeps it non-negative and keeps its mean, where dropping the components above
    ``f_c`` (a brick wall, a sinc kernel) rings."""
    f = np.abs(np.asarray(f_hz, dtype=np.float64))
    return np.clip(1.0 - f / float(cutoff_hz), 0.0, 1.0)


# ---------------------------------------------------------------------------- combs


@dataclass
class Comb:
    """A harmonic family: components ``members`` near ``harmonic·f0``."""

    f0: float
    members: np.ndarray  # int64[n] component indices
    harmonic: np.ndarray  # int64[n] their harmonic numbers
    extra_h: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    extra_c: np.ndarray = field(default_factory=lambda: np.zeros(0, np.complex128))
    extra_var: np.ndarray = field(default_factory=lambda: np.zeros(0))
    #: the power share of members off ``harmonic·f0`` (set where the comb is shown as
    #: envelope × pulse shape)
    side_share: float = 0.0

    @property
    def top(self) -> int:
        """The comb's extent (:func:`comb_top`): the degree its kernels are built on."""
        return comb_top(self.harmonic)

    @property
    def length(self) -> int:
        """1 + the highest harmonic held (members or completion)."""
        hs = [int(self.harmonic.max()) if self.harmonic.size else 0, self.top]
        if self.extra_h.size:
            hs.append(int(self.extra_h.max()))
        return max(hs) + 1


def _match(freqs, tol, f0, free):
    h = np.rint(freqs / f0)
    # a harmonic's sidebands (a source whose power wanders) lie at the same offsets for
    # every harmonic: 10⁻⁴ of f0 beyond the components' own 4/W
    ok = free & (h >= 1) & (np.abs(freqs - h * f0) <= np.minimum(tol + 1e-4 * f0, f0 / 4.0))
    return ok, h.astype(np.int64)


def find_combs(
    freqs,
    amps,
    tol_hz,
    *,
    candidates=(),
    min_harmonics: int = 2,
    min_fill: float = 0.3,
    max_combs: int = 8,
    eligible=None,
) -> list[Comb]:
    """Harmonic families among components.

    Parameters
    ----------
    freqs, amps : float64[n]
        The components (Hz, photons/s).
    tol_hz : float64[n]
        How far from ``h·f0`` a component may lie and belong to harmonic h (a few 1/W of
        its band, plus the spread of a harmonic's sidebands).
    candidates : iterable of float
        Fundamentals to try first (e.g. the adaptive plan's).
    min_harmonics : int
        Distinct harmonics a family needs (2: a laser seen at its first two harmonics is
        a pulse train too; two tones that happen to be harmonic stay sharp, as
        :func:`choose_comb_kernel` keeps any comb whose plain sum is physically possible).
    min_fill : float
        Distinct harmonics / highest harmonic a family needs (a comb is dense from 1 up).
    eligible : bool[n], optional
        Components that may belong to a comb.

    Returns
    -------
    list of Comb, strongest first.  f0 is refined by least squares on the strongest
    component of every harmonic.
    """
    f = np.asarray(freqs, np.float64)
    a = np.asarray(amps, np.float64)
    tol = np.broadcast_to(np.asarray(tol_hz, np.float64), f.shape)
    free = np.ones(f.size, bool) if eligible is None else np.asarray(eligible, bool).copy()
    free &= f > 0
    combs: list[Comb] = []
    tried: set[float] = set()
    while len(combs) < max_combs and free.sum() >= min_harmonics:
        fi = np.flatnonzero(free)
        strong = fi[np.argsort(-a[fi])][:12]
        # fundamentals are low: the lowest components that stand out (≥ 1/8 of the
        # strongest free one) are candidates too
        loud = fi[a[fi] >= a[strong[0]] / 8.0]
        lowest = loud[np.argsort(f[loud])][:12]
        cands = [float(c) for c in candidates] + [
            float(f[i] / k) for i in np.r_[lowest, strong].tolist() for k in (1, 2, 3, 4)
        ]
        best = None
        for f0 in cands:
            key = round(f0, 6)
            if key in tried or f0 <= 0:
                continue
            tried.add(key)
            for _ in range(3):  # match, refine f0 on the strongest of each harmonic, rematch
                ok, h = _match(f, tol, f0, free)
                if ok.sum() < min(min_harmonics, 3 if f0 >= 1e6 else min_harmonics):
                    break
                idx = np.flatnonzero(ok)
                hs = h[idx]
                strongest: dict[int, int] = {}
                for i, hh in zip(idx.tolist(), hs.tolist()):
                    if hh not in strongest or a[i] > a[strongest[hh]]:
                        strongest[hh] = i
                sh = np.array(list(strongest.keys()), np.float64)
                sf = f[list(strongest.values())]
                f0 = float(np.sum(sh * sf) / np.sum(sh * sh))
            ok, h = _match(f, tol, f0, free)
            distinct = np.unique(h[ok])
            # a pulsed source (≥ 1 MHz) seen at its fundamental only, with sidebands (its
            # intensity varies: the MicroTime bead scan) is a comb of one harmonic
            single = distinct.size == 1 and distinct[0] == 1 and f0 >= 1e6 and int(ok.sum()) >= 3
            if not single and (
                distinct.size < min_harmonics or distinct.size < min_fill * distinct.max()
            ):
                continue
            # a sub-harmonic explains as much amplitude with half its harmonics empty:
            # the fill decides (a comb is dense from 1 up)
            score = float(a[ok].sum()) * distinct.size / distinct.max()
            if best is None or score > best[0]:
                best = (score, f0, np.flatnonzero(ok), h[ok])
        if best is None:
            break
        _, f0, idx, hs = best
        combs.append(Comb(f0, idx.astype(np.int64), hs.astype(np.int64)))
        free[idx] = False
    return combs


def complete_comb(comb: Comb, top: int, probe) -> None:
    """Probe the harmonics ``1…top`` of ``comb`` that no member holds (in place).

    ``probe(freqs_hz) -> (complex128, float64)`` gives ``p_f`` on the members' window
    (tick 0 its origin) and its variance; they become ``comb.extra_*``."""
    have = set(comb.harmonic.tolist())
    missing = np.array([h for h in range(1, int(top) + 1) if h not in have], np.int64)
    if missing.size == 0:
        return
    comb.extra_h = missing
    comb.extra_c, comb.extra_var = probe(missing * comb.f0)


def _comb_series(comb: Comb, coeffs, freqs, t_c: float, degree_top: int) -> np.ndarray:
    """``B_h`` (h = 0…degree_top) of the comb at time ``t_c``: every member's coefficient
    rotated to its harmonic's frequency at ``t_c`` (sidebands folded onto their harmonic),
    plus the completion terms."""
    b = np.zeros(degree_top + 1, np.complex128)
    if comb.members.size:
        df = freqs[comb.members] - comb.harmonic * comb.f0
        np.add.at(b, comb.harmonic, coeffs[comb.members] * np.exp(2j * np.pi * df * t_c))
    if comb.extra_h.size:
        np.add.at(b, comb.extra_h, comb.extra_c)
    return b


def _periodic_min(b: np.ndarray, w: np.ndarray, dc: float) -> float:
    """min over one period of ``dc + Σ_h 2 Re(w_h B_h e^{2πihx})`` (FFT, 16 points per
    1/(top·f0))."""
    top = b.size - 1
    n = 1 << max(8, math.ceil(math.log2(16 * (top + 1))))
    spec = np.zeros(n, np.complex128)
    spec[1 : top + 1] = (w * b)[1:]
    y = dc + 2.0 * np.real(np.fft.ifft(spec)) * n
    return float(y.min())


def comb_top(harmonics) -> int:
    """A comb's extent: the largest harmonic h whose octave ``[h/2, h]`` holds at least
    half its harmonics (beyond it only stray matches)."""
    hs = np.unique(np.asarray(harmonics, np.int64))
    if hs.size == 0:
        return 0
    lo = np.searchsorted(hs, hs / 2.0, side="left")
    count = np.arange(1, hs.size + 1) - lo
    dense = np.flatnonzero(count >= np.maximum(1.0, 0.5 * (hs - np.ceil(hs / 2.0) + 1)))
    return int(hs[dense[-1]] if dense.size else hs[0])


def choose_comb_kernel(
    comb: Comb,
    coeffs,
    freqs,
    dc: float,
    var,
    exposure_s: float,
    *,
    edge: int = 0,
    n_times: int = 5,
):
    """The sharpest kernel that keeps a comb (with the dc) above −(its white noise sd).

    Tried in order: sharp (the plain sum: kept where it is already physically possible, a
    scene of tones); Fejér of degree ``min(2K, edge)``; Fejér of degree K; Jackson of
    degree K (K the comb's extent :func:`comb_top`, ``edge`` the last harmonic inside the
    probed bands).  Completed to its degree (:func:`complete_comb`), the Fejér sum of a
    comb is the photons folded on the period under Fejér's kernel: it is ≥ 0, and more, it
    stays above the comb's own floor (whatever else is in the flux), so the combs of
    several sources add up to a flux ≥ 0; degree 2K keeps a comb that fades into the noise
    sharper than its extent K would.  With sidebands folded onto their harmonics (a source
    whose power wanders) and at several times of the window it is measured.

    Returns ``(kind, degree, min_sharp, min_chosen, sd)`` (minima in
    photons/s over the times tried, sd the chosen sum's white sd)."""
    top, n_h = comb.top, comb.length
    times = np.linspace(0.0, exposure_s, n_times)
    series = [_comb_series(comb, coeffs, freqs, float(t), n_h - 1) for t in times]
    bare = Comb(comb.f0, comb.members, comb.harmonic)  # the sharp sum: components only
    series_sharp = [_comb_series(bare, coeffs, freqs, float(t), n_h - 1) for t in times]
    hs = np.arange(n_h)
    # the variance of harmonic h: its members' and completion terms'
    v_sharp = np.zeros(n_h)
    np.add.at(v_sharp, comb.harmonic, var[comb.members])
    v_h = v_sharp.copy()
    if comb.extra_h.size:
        np.add.at(v_h, comb.extra_h, np.asarray(comb.extra_var, np.float64))
    d2 = max(top, min(2 * top, int(edge))) if edge else top
    options = [("sharp", n_h - 1), ("fejer", d2)]
    options += [("fejer", top)] if d2 != top else []
    options.append(("jackson", top))
    min_sharp = None
    chosen = None
    for kind, deg in options:
        w = kernel_weights(hs, deg, kind)
        w[0] = 0.0
        sharp = kind == "sharp"
        sd = math.sqrt(float(np.sum(2.0 * w * w * (v_sharp if sharp else v_h))))
        m = min(_periodic_min(b, w, dc) for b in (series_sharp if sharp else series))
        if min_sharp is None:
            min_sharp = m
        chosen = (kind, deg, min_sharp, m, sd)
        if m >= -sd:
            break
    return chosen


# ---------------------------------------------------------------------------- low band


def continuum_extent(m, alpha: float) -> int:
    """The continuum's extent K (grid points): the largest kept m whose octave
    ``[m/2, m]`` holds at least ``max(3, 4·(expected false alarms))`` kept coefficients
    (beyond its extent only false alarms pass CFAR, ≈ α per grid point); with no dense
    octave 0 (scattered coefficients, no continuum to complete)."""
    ms = np.sort(np.asarray(m, dtype=np.int64))
    if ms.size == 0:
        return 0
    lo = np.searchsorted(ms, ms / 2.0, side="left")
    count = np.arange(1, ms.size + 1) - lo
    need = np.maximum(3.0, 4.0 * alpha * (ms / 2.0) / 0.6)
    dense = np.flatnonzero(count >= need)
    return int(ms[dense[-1]]) if dense.size else 0


def low_band_kde(ticks, exposure_ticks: int, w: float, degree: int, *, oversample: int = 8):
    """The photons' Fourier coefficients ``b_m``, m = 1…degree, on the window's grid m/W.

    The photons are binned to L bin centres (L a power of two ≥ oversample·(degree+1)): a
    non-negative measure too, each photon moved by ≤ W/(2L), so the Fejér series of the
    ``b_m`` is ≥ 0 exactly.  Returns complex128[degree] (photons/s, phase at tick 0).
    """
    n_bins = 1 << max(12, math.ceil(math.log2(oversample * (degree + 1))))
    u = np.asarray(ticks, dtype=np.float64) / float(exposure_ticks)
    bins = np.minimum((u * n_bins).astype(np.int64), n_bins - 1)
    h = np.bincount(bins, minlength=n_bins).astype(np.float64)
    m = np.arange(1, degree + 1)
    return np.fft.fft(h)[1 : degree + 1] * np.exp(-1j * np.pi * m / n_bins) / w


def series_min(dc: float, coeff_m, extra_x=(), extra_c=(), *, oversample: int = 16) -> float:
    """min over the window of ``dc + Σ_m 2Re(c_m e^{2πimu}) + Σ 2Re(z e^{2πixu})``
    (u ∈ [0, 1): t/W), on an FFT grid of ``oversample`` points per W/M."""
    c = np.asarray(coeff_m, np.complex128)
    top = c.size
    n = 1 << max(10, math.ceil(math.log2(oversample * (top + 1))))
    spec = np.zeros(n, np.complex128)
    spec[1 : top + 1] = c
    y = dc + 2.0 * np.real(np.fft.ifft(spec)) * n
    if len(extra_x):
        u = np.arange(n) / n
        for x, z in zip(np.asarray(extra_x).tolist(), np.asarray(extra_c).tolist()):
            y += 2.0 * np.real(z * np.exp(2j * np.pi * np.mod(x * u, 1.0)))
    return float(y.min())


# ---------------------------------------------------------------------------- noise


def pointwise_sd(shown, dc: float, white_var: float) -> np.ndarray:
    """``sqrt(white_var · max(shown, 0)/dc)``: the shown flux's noise sd (module docstring)."""
    y = np.asarray(shown, np.float64)
    if dc <= 0:
        return np.zeros_like(y)
    return np.sqrt(white_var * np.maximum(y, 0.0) / dc)


def timescale_windows(exposure_s: float, freqs, n: int = 4) -> tuple[list[float], list[float]]:
    """The four timescales a result is shown at: the exposure down to four periods of its
    fastest component, spaced geometrically, each smoothed at 5000/window (about the
    resolution of a 10 000-point plot).  Returns ``(windows, cutoffs_hz)``."""
    w = float(exposure_s)
    fr = [float(f) for f in freqs if f > 0]
    shortest = min(w, 4.0 / max(fr)) if fr else w / 1e3
    if shortest >= w:
        shortest = w / 1e3
    windows = [float(x) for x in np.geomspace(w, shortest, n)]
    return windows, [5000.0 / x for x in windows]


# ---------------------------------------------------------------------------- the display


@dataclass
class Display:
    """How a result is shown: a weight per component and completion terms.

    Attributes
    ----------
    weights : float64[n]
        The kernel weight of every component (1: shown as fitted).
    variances : float64[n]
        Variance of every component's complex coefficient (photons²/s²), unweighted.
    dc_variance : float
        Variance of the dc (N/W²).
    extra_f, extra_c, extra_var : float64[e], complex128[e], float64[e]
        Completion terms (probed coefficients no component holds: a comb's missing
        harmonics, the low band's series), their coefficients *weighted*, and their
        weighted variances ``w²σ²``.
    groups : list of dict
        Every comb and low band and the kernel it got (see :func:`build_display`).
    comp_role, extra_role : int8[n], int8[e]
        0: a term of the sum; 1: also a term of the *envelope* (dc + the low band), which
        multiplies the modulated combs; 2: a modulated comb's term (shown as
        ``envelope·(1 + comb/dc)``, see :func:`build_display`).
    """

    weights: np.ndarray
    variances: np.ndarray
    dc_variance: float
    extra_f: np.ndarray
    extra_c: np.ndarray
    extra_var: np.ndarray
    groups: list
    comp_role: np.ndarray | None = None
    extra_role: np.ndarray | None = None

    def roles(self):
        """``(comp_role, extra_role)``, zeros where not set."""
        cr = np.zeros(self.weights.size, np.int8) if self.comp_role is None else self.comp_role
        er = np.zeros(self.extra_f.size, np.int8) if self.extra_role is None else self.extra_role
        return np.asarray(cr, np.int8), np.asarray(er, np.int8)

    def record(self) -> dict:
        """JSON form (RESULT.json's ``display``)."""
        return {
            "weights": [float(f"{x:.6g}") for x in self.weights.tolist()],
            "variances": [float(f"{x:.6g}") for x in self.variances.tolist()],
            "dc_variance": float(self.dc_variance),
            "extra": {
                "frequency": self.extra_f.tolist(),
                "amplitude": (2.0 * np.abs(self.extra_c)).tolist(),
                "phase": np.angle(self.extra_c).tolist(),
                "variance": [float(f"{x:.6g}") for x in self.extra_var.tolist()],
                "role": self.roles()[1].tolist(),
            },
            "roles": self.roles()[0].tolist(),
            "groups": self.groups,
        }

    @classmethod
    def from_record(cls, rec: dict, n: int) -> Display:
        ex = rec.get("extra") or {}
        ef = np.asarray(ex.get("frequency", []), np.float64)
        ea = np.asarray(ex.get("amplitude", []), np.float64)
        ep = np.asarray(ex.get("phase", []), np.float64)
        w = np.asarray(rec.get("weights", np.ones(n)), np.float64)
        v = np.asarray(rec.get("variances", np.zeros(n)), np.float64)
        if w.size != n or v.size != n:
            raise ValueError(f"display record: {w.size} weights for {n} components")
        return cls(
            w,
            v,
            float(rec.get("dc_variance", 0.0)),
            ef,
            0.5 * ea * np.exp(1j * ep),
            np.asarray(ex.get("variance", np.zeros(ef.size)), np.float64),
            list(rec.get("groups", [])),
            np.asarray(rec.get("roles", np.zeros(n)), np.int8),
            np.asarray(ex.get("role", np.zeros(ef.size)), np.int8),
        )


@dataclass
class LowGroup:
    """The components of the low bands of one window, and how to complete them.

    ``idx``: component indices; ``w``: the window (s); ``w_exact``: W for f·W (grid
    numbers); ``alpha``: CFAR α; ``kde``: ``degree -> complex128[degree]`` (the photons'
    coefficients, :func:`low_band_kde`) or None (no photons: no completion); ``var``: a
    coefficient's variance on that window."""

    idx: np.ndarray
    w: float
    w_exact: float
    alpha: float
    var: float
    kde: object = None


def build_display(
    dc: float,
    freqs,
    coeffs,
    kinds,
    variances,
    *,
    tol_hz,
    exposure_s: float,
    dc_variance: float,
    windows_s=None,
    edge_hz: float = 0.0,
    low_groups=(),
    comb_eligible=None,
    candidates=(),
    comb_probe=None,
    max_terms: int = 40_000,
) -> Display:
    """The display of a result (module docstring).

    Parameters
    ----------
    dc : float
    freqs, coeffs, kinds : float64[n], complex128[n], list of str
        The components (Hz; ``C`` with the term ``2 Re(C e^{2πift})``; "line"/"continuum").
    variances : float64[n]
        Each coefficient's variance.
    tol_hz : float64[n]
        Harmonic-membership tolerance of every component (:func:`find_combs`).
    windows_s : float64[n] or float
        The window each component was fitted on (s; default the exposure).
    edge_hz : float
        The highest frequency probed (the bands' FMAX): combs are completed and tapered
        up to it, never beyond (0: to their extent only).
    exposure_s : float
        The window over which combs are checked.
    dc_variance : float
    low_groups : list of LowGroup
    comb_eligible : bool[n], optional
        Components that may belong to a comb (default: all but the low bands' continuum).
    candidates : iterable of float
        Fundamentals to try first.
    comb_probe : callable(member indices) -> (callable(freqs) -> (coeffs, variances)) or None
        How to probe a comb's missing harmonics (on the window of its members); None: no
        completion.
    max_terms : int
        Bound on the terms of the 2-D kernel of wandering combs (below).

    A comb whose power wanders (≥ 10 % of its power in sidebands, off h·f0: a pulsed
    source whose intensity fluctuates, the real T3 files) is the product of a slow
    envelope and a pulse shape; its harmonics' sum *added* to a low band shown apart goes
    below zero between the pulses wherever the envelope is below its mean.  Beside a low
    band on the same window such a comb is shown as that product: ``E(t)·(1 + P(t)/dc)``
    with ``E`` = dc + the low band's complete series (≥ 0) and ``P`` the comb's mean pulse
    shape, every harmonic 1…d probed at h·f0 under Fejér's kernel (``dc + P ≥ 0``, the
    photons folded on the period): ≥ 0 by construction, its sidebands those of the
    envelope, its mean over the window E's (the cross terms lie at h·f0 ± m/W, never near
    0).  (A 2-D kernel over every ``p(h·f0 + m/W)`` is the exact alternative; with the
    low band's resolution it needs ~10⁶ terms on the real files.)  Roles say which terms
    are the envelope and which the pulse (:class:`Display`).
    """
    f = np.asarray(freqs, np.float64)
    c = np.asarray(coeffs, np.complex128)
    var = np.asarray(variances, np.float64)
    kinds = list(kinds)
    if windows_s is None:
        windows_s = exposure_s
    n = f.size
    weights = np.ones(n)
    ex_f: list[np.ndarray] = []
    ex_c: list[np.ndarray] = []
    ex_v: list[np.ndarray] = []
    groups: list[dict] = []
    low_cont = np.zeros(n, bool)
    for g in low_groups:
        gi = np.asarray(g.idx, np.int64)
        low_cont[gi[[kinds[i] == "continuum" for i in gi.tolist()]]] = True
    elig = ~low_cont if comb_eligible is None else np.asarray(comb_eligible, bool) & ~low_cont
    combs = find_combs(f, 2.0 * np.abs(c), tol_hz, candidates=candidates, eligible=elig)
    wins = np.broadcast_to(np.asarray(windows_s, np.float64), f.shape)
    comb2d = []
    ex_r: list = []
    comp_role = np.zeros(n, np.int8)
    for comb in combs:
        top = comb.top
        edge = int(math.floor(edge_hz / comb.f0 + 1e-9)) if edge_hz else 0
        degree_max = max(top, min(2 * top, edge)) if edge else top
        # every harmonic's own line (the strongest member within 1.5/W of h·f0) is put at
        # h·f0 exactly, its phase kept at the middle of its window: fitted one by one, the
        # harmonics' frequencies scatter by ~1/W and their sum stops being a pulse train
        # outside the window they were fitted on
        f_use, c_use = f.copy(), c.copy()
        snapped_list = []
        for h in np.unique(comb.harmonic).tolist():
            mem = comb.members[comb.harmonic == h]
            near = mem[np.abs(f[mem] - h * comb.f0) <= 1.5 / wins[mem]]
            if near.size:
                j = int(near[np.argmax(np.abs(c[near]))])
                c_use[j] = c[j] * np.exp(2j * np.pi * (f[j] - h * comb.f0) * wins[j] / 2.0)
                f_use[j] = h * comb.f0
                snapped_list.append(j)
        snapped = np.array(snapped_list, np.int64)
        # a comb whose power wanders (sidebands: members off h·f0) beside a low band on the
        # same window is shown as envelope × pulse shape (below)
        p_all = float(np.sum(np.abs(c[comb.members]) ** 2))
        p_side = p_all - float(np.sum(np.abs(c[snapped]) ** 2)) if snapped.size else p_all
        lg = next(
            (
                g
                for g in low_groups
                if g.kde is not None
                and abs(g.w - float(np.median(wins[comb.members]))) <= 1e-9 * g.w
            ),
            None,
        )
        if comb_probe is not None and lg is not None and p_side >= 0.1 * p_all and top >= 1:
            comb.side_share = p_side / p_all
            comb2d.append((comb, degree_max, edge, lg))
            continue
        completed = 0
        if comb_probe is not None and top >= 1:
            probe = comb_probe(comb.members)
            if probe is not None:
                complete_comb(comb, degree_max, probe)
                completed = int(comb.extra_h.size)
        kind, deg, m_sharp, m_shown, sd = choose_comb_kernel(
            comb, c_use, f_use, dc, var, exposure_s, edge=edge
        )
        rec = {
            "kind": "comb",
            "f0": comb.f0,
            "harmonics": top,
            "band_edge_harmonic": edge,
            "n_components": int(comb.members.size),
            "completed": completed,
            "kernel": kind,
            "degree": int(deg),
            "min_sharp_over_dc": m_sharp / dc if dc > 0 else 0.0,
            "min_over_dc": m_shown / dc if dc > 0 else 0.0,
            "noise_sd": sd,
        }
        groups.append(rec)
        if kind == "sharp":
            continue
        weights[comb.members] = kernel_weights(comb.harmonic, deg, kind)
        if snapped.size:
            ws = weights[snapped]
            ok = ws > 0
            ex_f.append(f_use[snapped][ok])
            ex_c.append((ws * c_use[snapped])[ok])
            ex_v.append((ws**2 * var[snapped])[ok])
            ex_r.append(np.zeros(int(ok.sum()), np.int8))
            weights[snapped] = 0.0
        if comb.extra_h.size:
            we = kernel_weights(comb.extra_h, deg, kind)
            ok = we > 0
            ex_f.append(comb.extra_h[ok] * comb.f0)
            ex_c.append(we[ok] * comb.extra_c[ok])
            ex_v.append(we[ok] ** 2 * np.asarray(comb.extra_var)[ok])
            ex_r.append(np.zeros(int(ok.sum()), np.int8))
    lines = np.array([k != "continuum" for k in kinds], bool)
    for g in low_groups:
        gi = np.asarray(g.idx, np.int64)
        cont = gi[low_cont[gi]]
        if cont.size == 0:
            continue
        m = np.rint(f[cont] * g.w_exact).astype(np.int64)
        deg = continuum_extent(m, g.alpha)
        rec = {
            "kind": "low_band",
            "window": g.w,
            "n_continuum": int(cont.size),
            "extent_hz": deg / g.w_exact,
        }
        if deg > max_terms:  # the series' resolution W/K is bounded by the term budget
            rec["reduced_from_degree"] = int(deg)
            deg = max_terms
        # with modulated combs the low band is their envelope: it must be the complete
        # series (≥ 0 by construction), never the thresholded fit
        mine2d = [x for x in comb2d if x[3] is g]
        fitted_min = None
        if not mine2d and deg >= 1:
            # the sharpest that works: the low band as fitted, where it does not go below
            # zero beyond its noise (a sparse scene keeps its coefficients as they are)
            mine = gi[weights[gi] > 0]
            n_pts = int(min(1 << 16, 16 * (deg + 1)))
            u = (np.arange(n_pts) + 0.5) / n_pts * g.w
            y = np.full(n_pts, dc)
            for i0 in range(0, mine.size, 256):
                sel = mine[i0 : i0 + 256]
                z = (weights[sel] * c[sel])[None, :]
                y += 2.0 * np.real(z * np.exp(2j * np.pi * np.outer(u, f[sel]))).sum(axis=1)
            sd_fit = math.sqrt(dc_variance + float(np.sum(2.0 * weights[mine] ** 2 * var[mine])))
            fitted_min = float(y.min())
            if fitted_min >= -sd_fit:
                deg = 0
        if g.kde is None or deg < 1:
            rec.update(kernel="as fitted (Fejér to the band's FMAX)", completed=0)
            if fitted_min is not None:
                rec["min_over_dc"] = fitted_min / dc if dc > 0 else 0.0
            groups.append(rec)
            continue
        b_all = np.asarray(g.kde(deg), np.complex128)
        mm = np.arange(1, deg + 1)
        # lines (any component not continuum) near the series: their lobes are removed
        near = np.flatnonzero(lines & (f * g.w_exact <= deg + 256))
        from .kernel import window_kernel

        b = b_all.copy()
        for i in near.tolist():
            x = f[i] * g.w_exact
            b -= c[i] * window_kernel(mm - x) + np.conj(c[i]) * window_kernel(mm + x)
        wk = kernel_weights(mm, deg, "fejer")
        sd = math.sqrt(dc_variance + float(np.sum(2.0 * wk * wk * g.var)))
        shown_lines = near[weights[near] > 0]
        lx = f[shown_lines] * g.w_exact
        lc = c[shown_lines] * weights[shown_lines]
        low_min = series_min(dc, wk * b, lx, lc)
        lines_in = False
        if low_min < -sd and shown_lines.size:
            # the lines, fitted apart, ring against the series: leave them in it (tapered)
            b = b_all.copy()
            keep = np.setdiff1d(near, shown_lines)
            for i in keep.tolist():
                x = f[i] * g.w_exact
                b -= c[i] * window_kernel(mm - x) + np.conj(c[i]) * window_kernel(mm + x)
            weights[shown_lines] = 0.0
            lines_in = True
            low_min = series_min(dc, wk * b)
        weights[cont] = 0.0
        ok = wk > 0
        ex_f.append(mm[ok] / g.w_exact)
        ex_c.append((wk * b)[ok])
        ex_v.append(wk[ok] ** 2 * g.var)
        if mine2d:  # the envelope of the modulated combs: dc + this series + its lines
            ex_r.append(np.ones(int(ok.sum()), np.int8))
            env = gi[(weights[gi] > 0) & lines[gi]]
            comp_role[env] = 1
        else:
            ex_r.append(np.zeros(int(ok.sum()), np.int8))
        rec.update(
            kernel="fejer",
            degree=int(deg),
            completed=int(deg),
            lines_in_kernel=lines_in,
            min_over_dc=low_min / dc if dc > 0 else 0.0,
            noise_sd=sd,
        )
        groups.append(rec)

    for comb, d, edge, _g in comb2d:
        # the comb's mean pulse shape: every harmonic 1…d probed at h·f0 over the window
        # (the photons folded on the period), under Fejér's kernel: 1 + comb/dc ≥ 0
        hh = np.arange(1, d + 1)
        probe = comb_probe(comb.members)
        pc, pv = probe(hh * comb.f0)
        wgt = kernel_weights(hh, d, "fejer")
        ok = wgt > 0
        ex_f.append((hh * comb.f0)[ok])
        ex_c.append((wgt * pc)[ok])
        ex_v.append((wgt**2 * pv)[ok])
        ex_r.append(np.full(int(ok.sum()), 2, np.int8))
        weights[comb.members] = 0.0
        groups.append(
            {
                "kind": "comb",
                "f0": comb.f0,
                "harmonics": comb.top,
                "band_edge_harmonic": edge,
                "n_components": int(comb.members.size),
                "completed": int(ok.sum()),
                "kernel": "fejer, times the low band (envelope x pulse)",
                "degree": int(d),
                "sideband_share": float(comb.side_share),
                "noise_sd": math.sqrt(float(np.sum(2.0 * wgt**2 * pv))),
            }
        )

    def cat(xs, dt):
        return np.concatenate(xs).astype(dt) if xs else np.zeros(0, dt)

    return Display(
        weights,
        var,
        float(dc_variance),
        cat(ex_f, np.float64),
        cat(ex_c, np.complex128),
        cat(ex_v, np.float64),
        groups,
        comp_role,
        cat(ex_r, np.int8),
    )


def membership_tolerance(freqs, windows_s) -> np.ndarray:
    """How far from ``h·f0`` a component may be and count as harmonic h: 4/W of its band
    (:func:`find_combs` adds 10⁻⁴·f0 for sidebands)."""
    return 4.0 / np.broadcast_to(np.asarray(windows_s, np.float64), np.shape(freqs))


def _spec_fmin(spec) -> float:
    try:
        return float(str(spec).split(":")[0])
    except ValueError:
        return math.inf


def display_of_result(result: dict) -> Display:
    """A RESULT.json's display: its ``display`` record, or one built from its components
    alone (no photons: combs are not completed, the low band is shown as fitted)."""
    comps = result.get("components", [])
    n = len(comps)
    rec = result.get("display")
    if isinstance(rec, dict) and "weights" in rec:
        return Display.from_record(rec, n)
    from .plan import DC_GUARD_BINS

    bands = result.get("bands") or []
    exposure = float(result.get("exposure", 1.0))
    n_ts = float(result.get("n_timestamps", 0) or 0)
    dc_var = n_ts / exposure**2
    f = np.array([c["frequency"] for c in comps], np.float64)
    cc = np.array([0.5 * c["amplitude"] * np.exp(1j * c["phase"]) for c in comps], complex)
    kinds = [c.get("kind", "line") for c in comps]
    wins = np.full(n, exposure)
    var = np.full(n, dc_var)
    low: dict[float, list[int]] = {}
    alphas: dict[float, float] = {}
    for i, c in enumerate(comps):
        b = c.get("band")
        if isinstance(b, int) and 0 <= b < len(bands):
            bd = bands[b]
            w = float(bd.get("window", exposure))
            wins[i] = w
            var[i] = float(bd.get("n_timestamps", n_ts)) / w**2
            if _spec_fmin(bd.get("spec", "inf")) * w < DC_GUARD_BINS:
                low.setdefault(w, []).append(i)
                alphas[w] = max(alphas.get(w, 0.0), float(bd.get("alpha", 1e-6)))
    groups = [
        LowGroup(np.array(ix, np.int64), w, w, alphas[w], float(var[ix[0]]))
        for w, ix in low.items()
    ]
    cands = [
        float(x["frequency"])
        for x in ((result.get("adaptive") or {}).get("fundamentals") or [])
        if isinstance(x, dict) and "frequency" in x
    ]
    return build_display(
        float(result["dc"]),
        f,
        cc,
        kinds,
        var,
        tol_hz=membership_tolerance(f, wins),
        exposure_s=exposure,
        dc_variance=dc_var,
        windows_s=wins,
        edge_hz=max([float(b.get("fmax", 0.0)) for b in bands], default=0.0),
        low_groups=groups,
        candidates=cands,
    )


def shown_timescales(flux, exposure_s: float, *, n: int = 4000) -> list[dict]:
    """The four timescales of a result's plot (:func:`timescale_windows`, centred at the
    window's middle as ``fluxprobe plot`` draws them, means over ``n`` equal intervals),
    each with the shown flux (smoothed at its cutoff, :meth:`FluxFunction.smooth`) and the
    sharp one (low-passed, as before):
    ``min_over_dc``, ``noise_sd_over_dc`` (the white sd), ``below_noise`` (the shown
    minimum more than 4 pointwise sd below zero), and the same for the sharp sum."""
    windows, cutoffs = timescale_windows(exposure_s, flux.frequencies)
    dc = flux.dc if flux.dc > 0 else 1.0
    out = []
    for w, fc in zip(windows, cutoffs):
        start = 0.0 if w >= exposure_s else exposure_s / 2 - w / 2
        row = {"window": w, "start": start, "cutoff_hz": fc}
        for key, ff, sharp in (
            ("", flux.smooth(fc), False),
            ("sharp_", flux.lowpass(fc), True),
        ):
            # means over n equal intervals, as the plot draws them (one NUFFT)
            y = ff.grid_means(repr(float(start)), repr(w / n), n, sharp=sharp)
            sd = ff.noise_sd(None, sharp=sharp, values=y)
            wv = ff.white_variance(sharp=sharp)
            i = int(np.argmin(y))
            row[key + "min_over_dc"] = float(y[i] / dc)
            row[key + "noise_sd_over_dc"] = float(math.sqrt(wv) / dc) if wv else 0.0
            row[key + "below_noise"] = bool(np.any(y < -4.0 * sd))
        out.append(row)
    return out


def lattice_weights(orders, kind: str = "fejer") -> np.ndarray:
    """Kernel weights of an image's shared frequency set (:mod:`probing.imaging`).

    Every pixel is probed at the lattice ``Σ_i n_i·F_i`` of its fundamentals, each
    harmonic up to its limit: complete combs, so the product of one kernel per fundamental,
    ``Π_i w(|n_i|, K_i)`` (K_i the highest order of F_i in the set), weights the Fourier
    coefficients of a non-negative kernel in the pixel's phases — frames of a video
    rendered from them are ≥ 0 (their mean over a frame is a further non-negative box).
    Rows not on the lattice (all orders 0: given frequencies) keep weight 1.

    Parameters
    ----------
    orders : int[K, F]
    kind : {"fejer", "jackson", "sharp"}
    """
    o = np.abs(np.asarray(orders, dtype=np.int64))
    if o.ndim != 2 or o.size == 0:
        return np.ones(o.shape[0] if o.ndim else 0)
    w = np.ones(o.shape[0])
    for i in range(o.shape[1]):
        top = int(o[:, i].max())
        if top > 0:
            w *= kernel_weights(o[:, i], top, kind)
    w[~np.any(o != 0, axis=1)] = 1.0
    return w
