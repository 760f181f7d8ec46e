"""Combs (harmonic families among components) and their kernels (:mod:`probing.display`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .kernels import kernel_weights

__all__ = [
    "Comb",
    "choose_comb_kernel",
    "comb_top",
    "complete_comb",
    "find_combs",
    "membership_tolerance",
]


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


def _candidates(f, a, free, candidates) -> list[float]:
    """Fundamentals to try: the given ones, then f/1…f/4 of the 12 strongest free components
    and of the 12 lowest that stand out (≥ 1/8 of the strongest free one: fundamentals are
    low)."""
    fi = np.flatnonzero(free)
    strong = fi[np.argsort(-a[fi])][:12]
    loud = fi[a[fi] >= a[strong[0]] / 8.0]
    lowest = loud[np.argsort(f[loud])][:12]
    return [float(c) for c in candidates] + [
        float(f[i] / k) for i in np.r_[lowest, strong].tolist() for k in (1, 2, 3, 4)
    ]


def _refine(f, a, tol, f0: float, free, min_harmonics: int) -> float:
    """f0 by least squares on the strongest component of every matched harmonic: match,
    refine, rematch, three times (or until too few components match)."""
    for _ in range(3):
        ok, h = _match(f, tol, f0, free)
        if ok.sum() < min(min_harmonics, 3 if f0 >= 1e6 else min_harmonics):
            break
        idx = np.flatnonzero(ok)
        strongest: dict[int, int] = {}
        for i, hh in zip(idx.tolist(), h[idx].tolist()):
            if hh not in strongest or a[i] > a[strongest[hh]]:
                strongest[hh] = i
        sh = np.array(list(strongest.keys()), np.float64)
        sf = f[list(strongest.values())]
        f0 = float(np.sum(sh * sf) / np.sum(sh * sh))
    return f0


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
        best = None
        for f0 in _candidates(f, a, free, candidates):
            key = round(f0, 6)
            if key in tried or f0 <= 0:
                continue
            tried.add(key)
            f0 = _refine(f, a, tol, f0, free, min_harmonics)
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


def membership_tolerance(freqs, windows_s) -> np.ndarray:
    """How far from ``h·f0`` a component may be and count as harmonic h: 4/W of its band
    (:func:`find_combs` adds 10⁻⁴·f0 for sidebands)."""
    return 4.0 / np.broadcast_to(np.asarray(windows_s, np.float64), np.shape(freqs))
