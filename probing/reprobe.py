"""Exact re-probing of many given frequencies at once (the fitting stage's engine).

The component fit (:mod:`probing.components`, steps 3–4) probes the stream again at the
fitted line frequencies and on the 1/W grids of clusters.  One exact direct sum costs M
sine/cosine pairs per frequency (57 ms at M = 940k on an idle core; 1700 lines of the E.2.2
room scan: 99 s).  Here the frequencies are split into groups that share most of the work,
each with its phases reduced *exactly* from integer ticks (128-bit phase words,
:mod:`probing.phase`) relative to the group:

* **combs** — frequencies ``f = b₀ + k·f₀ + ε`` close (``|ε| ≤ D ≤`` :data:`COMB_OFFSET_BINS`/W)
  to the harmonics of a spacing ``f₀`` found in the set itself (a laser's harmonics, a fan ×
  laser's sidebands).  With ``τ_j = W/2 + (W/2)·s_j`` (``s_j ∈ [−1, 1]``),

      p(f) = (e^{−iπεW}/W) Σ_{l<L} (πεW)^l · T_l(k),
      T_l(k) = Σ_j u_j (−i s_j)^l / l! · e^{−i (k−k_c) x_j},

  ``u_j = e^{−2πi (b₀ + k_c f₀) τ_j}`` and ``x_j = 2π·frac(f₀ τ_j)`` both from phase words:
  L type-1 NUFFTs over the harmonic index (one batch of ``n_trans``) serve every member.
  The Taylor tail is ``≤ (πDW)^L/L!·(1 − πDW/(L+1))⁻¹`` of M/W; L is the smallest count
  below ``tol``.  The NUFFT adds ≤ ``eps·e^{πDW}`` of M/W (its error is relative to the
  ℓ¹ norm of the weights, and ``Σ_l (πDW)^l/l! ≤ e^{πDW}``).
* **clusters** — frequencies within :data:`CLUSTER_SPAN_BINS`/W of each other (a cluster's
  lines, its 1/W grid): ``f = F + δ``, with ``u_j = e^{−2πiFτ_j}`` exact and the small
  ``δ·(τ_j − W/2)`` in float64 (≤ 10⁴ cycles, error ≲ 10⁻¹² cycle), one type-3 NUFFT over
  the offsets (error ≤ eps of M/W, as above).
* the rest, one by one: the exact direct sum (:func:`probing.direct.probe_words`), over
  threads.

With the defaults (``eps = 1e-12``, ``tol = 1e-13``) every value is within ~5·10⁻¹² of
M/W of the exact direct sum at the same float64 frequency (tested against it on random
frequencies, combs and clusters, bound 10⁻¹⁰·M/W: tests/probing/test_reprobe.py), i.e.
≲ 10⁻⁸ of the noise level √M/W at M = 10⁶.  The tolerance handed to finufft is
``achievable(eps, modes)`` (:mod:`probing.tolerance`): finufft ≥ 2.6 refuses 1e-12 above
~2900 harmonics (its floor is ``0.35·ε·modes``), so a longer comb runs at its floor ×
1.25 — 6.4·10⁻¹² at 2^15 harmonics, where the measured error was 1.6·10⁻¹⁴ of M/W
(tests/probing/test_tolerance.py asserts ≤ 10·eps_used·M/W).
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
import numpy.typing as npt

from .direct import probe_words
from .phase import cycles_word, cycles_words, phase_words, split_word, word_to_radians
from .stream import Stream, map_halves
from .tolerance import achievable, achievable_type3

__all__ = [
    "CLUSTER_SPAN_BINS",
    "COMB_OFFSET_BINS",
    "Group",
    "plan_groups",
    "probe_many",
    "taylor_terms",
]

#: Largest offset |ε|·W of a comb member from its harmonic.
COMB_OFFSET_BINS = 0.5
#: Largest span (in 1/W) of a cluster group; consecutive members closer than this.
CLUSTER_SPAN_BINS = 4096.0
#: A comb is used when it has at least this many members more than its transforms.
_COMB_MARGIN = 4
#: A comb member has no other frequency closer than this (in 1/W).
_ALONE_BINS = 16.0
#: Most harmonics (modes) in one comb transform.
_MAX_MODES = 1 << 18
#: Memory cap of one batch of NUFFT weights (bytes).
_BATCH_BYTES = 256e6


def taylor_terms(a_max: float, tol: float = 1e-13) -> int:
    """Smallest L ≥ 1 with ``a^L/L!·(1 − a/(L+1))⁻¹ < tol`` (``a = πDW``): the Taylor tail
    of ``e^{−i a s}``, ``|s| ≤ 1``, relative to M/W."""
    a = float(a_max)
    if a <= 0.0:
        return 1
    log_term = 0.0
    for l in range(1, 10_000):
        log_term += math.log(a) - math.log(l)
        if l + 1 > a and math.exp(log_term) / (1.0 - a / (l + 1)) < tol:
            return l
    raise ValueError(f"comb offsets too wide: πDW = {a:g}")


@dataclass(frozen=True)
class Group:
    """Frequencies probed together (indices into the sorted unique frequencies).

    ``kind`` is ``"comb"`` (``f = b0 + k·f0 + ε``: ``harmonics`` k, ``offsets`` ε in Hz),
    ``"cluster"`` (``f = base + offsets``) or ``"direct"``."""

    kind: str
    members: np.ndarray
    f0: Fraction | None = None
    b0: Fraction | None = None
    harmonics: np.ndarray | None = None
    offsets: np.ndarray | None = None


def _densest(values: np.ndarray, width: float) -> np.ndarray:
    """Indices (into sorted ``values``) of the largest subset within ``width`` of each other."""
    hi = np.searchsorted(values, values + width, side="right")
    i = int(np.argmax(hi - np.arange(values.size)))
    return np.arange(i, hi[i])


def _find_comb(f: np.ndarray, w: float, d_max: float) -> tuple[float, float, np.ndarray] | None:
    """The comb ``f_ref + k·c`` that covers most of ``f`` (sorted, Hz) within ``d_max`` Hz.

    Spacings are the consecutive differences wider than the cluster scale; the densest one
    seeds the comb, which is refined by least squares over members at growing harmonic
    distance (so that the spacing's error never exceeds ``d_max`` at the next extension).
    Returns ``(c, f_ref, member mask)`` or None."""
    d = np.diff(f)
    wide = np.flatnonzero(d * w > _ALONE_BINS)
    if wide.size < 2:
        return None
    order = np.argsort(d[wide])
    dv = d[wide][order]
    sel = _densest(dv, 2.0 * d_max)
    if sel.size < 2:
        return None
    c = float(np.median(dv[sel]))
    i0 = int(wide[order][sel[sel.size // 2]])
    f_ref = float(f[i0])
    rel = f - f_ref
    k_far = float(np.max(np.abs(rel))) / c + 1.0
    span = 4.0
    while True:
        k = np.rint(rel / c)
        e = rel - k * c
        m = (np.abs(k) <= span) & (np.abs(e) <= d_max)
        if np.count_nonzero(m) >= 2 and np.ptp(k[m]) > 0:
            # e ≈ δc·k + β: the spacing's and the reference's corrections
            a = np.stack([k[m], np.ones(int(m.sum()))], axis=1)
            (dc, beta), *_ = np.linalg.lstsq(a, e[m], rcond=None)
            c += float(dc)
            f_ref += float(beta)
            rel = f - f_ref
        if span >= k_far:
            break
        span *= 4.0
    k = np.rint(rel / c)
    member = np.abs(rel - k * c) <= d_max
    return c, f_ref, member


def plan_groups(f_sorted: np.ndarray, w: float, *, tol: float = 1e-13) -> list[Group]:
    """Split sorted unique frequencies (Hz) into combs, clusters and direct singletons.

    ``w`` is the window (s).  Combs are searched first (up to four), while one covers at
    least :data:`_COMB_MARGIN` more frequencies than it needs transforms; the rest are
    grouped by proximity (:data:`CLUSTER_SPAN_BINS`); groups of one are direct."""
    f = np.asarray(f_sorted, dtype=np.float64)
    # comb members are lines on their own: frequencies of a dense cluster (a 1/W grid)
    # are cheaper in their cluster's transform, and a dense grid has a point near every
    # harmonic of any spacing
    gap = np.diff(f) * w
    alone = np.ones(f.size, bool)
    alone[1:] &= gap > _ALONE_BINS
    alone[:-1] &= gap > _ALONE_BINS
    left = np.flatnonzero(alone)
    rest = np.flatnonzero(~alone)
    groups: list[Group] = []
    d_max = COMB_OFFSET_BINS / w
    for _ in range(4):
        if left.size < 8:
            break
        found = _find_comb(f[left], w, d_max)
        if found is None:
            break
        c, f_ref, member = found
        idx = left[member]
        f0, b0 = Fraction(c), Fraction(f_ref)
        ks = np.empty(idx.size, dtype=np.int64)
        es = np.empty(idx.size)
        for j, fi in enumerate(f[idx].tolist()):
            r = Fraction(fi) - b0
            kk = round(r / f0)
            ks[j] = kk
            es[j] = float(r - kk * f0)
        # runs of at most _MAX_MODES harmonics (the transforms' size), each worth its cost
        order = np.argsort(ks, kind="stable")
        taken = np.zeros(f.size, bool)
        start = 0
        while start < order.size:
            stop = int(np.searchsorted(ks[order], ks[order[start]] + _MAX_MODES, "left"))
            run = order[start:stop]
            n_terms = taylor_terms(math.pi * float(np.max(np.abs(es[run]))) * w, tol)
            if run.size >= n_terms + _COMB_MARGIN:
                groups.append(Group("comb", idx[run], f0, b0, ks[run], es[run]))
                taken[idx[run]] = True
            start = stop
        if not taken.any():
            break
        left = left[~taken[left]]
    left = np.sort(np.concatenate([left, rest]))
    if left.size:
        gaps = np.flatnonzero(np.diff(f[left]) * w > CLUSTER_SPAN_BINS)
        for part in np.split(left, gaps + 1):
            # a long chain of close frequencies: cut it at the span
            start = 0
            while start < part.size:
                stop = int(
                    np.searchsorted(f[part], f[part[start]] + CLUSTER_SPAN_BINS / w, "right")
                )
                chunk = part[start:stop]
                if chunk.size == 1:
                    groups.append(Group("direct", chunk))
                else:
                    base = Fraction(float(f[chunk[chunk.size // 2]]))
                    off = np.array([float(Fraction(x) - base) for x in f[chunk].tolist()])
                    groups.append(Group("cluster", chunk, b0=base, offsets=off))
                start = stop
    return groups


def _exact_phasor(ticks: np.ndarray, freq: Fraction, q: Fraction) -> np.ndarray:
    """``e^{−2πi·freq·τ_j}`` from exact phase words (freq in Hz, τ_j = ticks·q)."""
    hi, lo = split_word(cycles_word(freq * q))
    return np.exp(-1j * word_to_radians(phase_words(ticks, hi, lo)))


def _probe_comb(
    ticks: np.ndarray,
    window: Stream,
    g: Group,
    s: np.ndarray,
    eps: float,
    tol: float,
    nthreads: int,
) -> np.ndarray:
    """A comb's members from the photons ``ticks`` of the window (unnormalised by 1/W)."""
    import finufft  # deferred: heavy (finufft, a native library)

    # a comb group carries all four (Group's docstring)
    assert g.f0 is not None and g.b0 is not None
    assert g.harmonics is not None and g.offsets is not None
    w = float(window.exposure_ticks * window.resolution)
    a_max = math.pi * float(np.max(np.abs(g.offsets))) * w
    n_terms = taylor_terms(a_max, tol)
    k_lo, k_hi = int(g.harmonics.min()), int(g.harmonics.max())
    n_modes = k_hi - k_lo + 1
    b = n_modes + (n_modes & 1)
    kc = k_lo + b // 2
    q = window.resolution
    hi, lo = split_word(cycles_word(g.f0 * q))
    x = word_to_radians(phase_words(ticks, hi, lo))
    u = _exact_phasor(ticks, g.b0 + kc * g.f0, q)
    nb = max(1, min(n_terms, int(_BATCH_BYTES // (16 * max(ticks.size, 1)))))
    e = achievable(eps, b)  # never below finufft's floor for b modes
    plan = finufft.Plan(
        1, (b,), n_trans=nb, eps=e, isign=-1, dtype="complex128", modeord=0, nthreads=nthreads
    )
    plan.setpts(x)
    terms = np.empty((n_terms, n_modes), dtype=np.complex128)
    ms = -1j * s
    cur = u
    for l0 in range(0, n_terms, nb):
        l1 = min(n_terms, l0 + nb)
        c = np.zeros((nb, ticks.size), dtype=np.complex128)
        for r, l in enumerate(range(l0, l1)):
            if l:
                cur = cur * ms / l
            c[r] = cur
        out = plan.execute(c if nb > 1 else c[0]).reshape(nb, b)
        terms[l0:l1] = out[: l1 - l0, :n_modes]
    ae = math.pi * w * g.offsets  # πεW
    powers = ae[None, :] ** np.arange(n_terms)[:, None]
    cols = terms[:, g.harmonics - k_lo]
    return np.exp(-1j * ae) * np.einsum("ln,ln->n", powers, cols)


def _probe_cluster(
    ticks: np.ndarray, window: Stream, g: Group, t_c: np.ndarray, eps: float, nthreads: int
) -> np.ndarray:
    """A cluster's members from the photons ``ticks`` of the window (unnormalised)."""
    import finufft  # deferred: heavy (finufft, a native library)

    assert g.b0 is not None and g.offsets is not None  # a cluster group carries both
    w = float(window.exposure_ticks * window.resolution)
    u = _exact_phasor(ticks, g.b0, window.resolution)
    s = 2.0 * np.pi * g.offsets
    e = achievable_type3(eps, 0.5 * w, float(np.max(np.abs(s), initial=1.0)))
    out = finufft.nufft1d3(t_c, u, s, isign=-1, eps=e, nthreads=nthreads)
    return np.exp(-1j * np.pi * g.offsets * w) * out


def _probe_direct(ticks: np.ndarray, hi: np.ndarray, lo: np.ndarray, workers: int) -> np.ndarray:
    """Exact direct sums (unnormalised) at the frequencies of words ``hi, lo``."""
    if workers <= 1 or hi.size < 2:
        return probe_words(ticks, hi, lo, 1.0)
    parts = np.array_split(np.arange(hi.size), min(workers, hi.size))
    with ThreadPoolExecutor(max_workers=len(parts), thread_name_prefix="fluxprobe-reprobe") as ex:
        res = list(ex.map(lambda ix: probe_words(ticks, hi[ix], lo[ix], 1.0), parts))
    return np.concatenate(res)


def probe_many(
    window: Stream,
    freqs_hz: npt.ArrayLike,
    *,
    eps: float = 1e-12,
    tol: float = 1e-13,
    nthreads: int = 1,
) -> np.ndarray:
    """``p_f = (1/W) Σ_j e^{−2πifτ_j}`` at many frequencies, batched (module docstring).

    Parameters
    ----------
    window : Stream
        The window's timestamps (W its exposure).
    freqs_hz : float64[K]
        Frequencies (Hz), any order, repeats allowed; not checked for aliasing (the
        callers' bands are).
    eps : float
        NUFFT tolerance (relative to M/W).
    tol : float
        Taylor truncation of the comb offsets (relative to M/W).
    nthreads : int
        Threads for the NUFFTs and the direct sums.  Default 1: finufft's OpenMP start-up
        costs ~0.3 s per call with 2 threads on a loaded 2-core machine (measured, against
        0.01–0.02 s for a whole type-3 transform of 4000 points with 1), and the fit runs
        beside other work.

    Returns
    -------
    complex128[K]
        ``p_f`` (photons/s), within ~5·10⁻¹² of M/W of the exact direct sum.
    """
    f = np.asarray(freqs_hz, dtype=np.float64).ravel()
    out = np.zeros(f.size, dtype=np.complex128)
    if f.size == 0 or window.n == 0:
        return out
    nt = max(1, int(nthreads))
    uniq, inv = np.unique(f, return_inverse=True)
    w = float(window.exposure_ticks * window.resolution)
    groups = plan_groups(uniq, w, tol=tol)
    direct = [g.members for g in groups if g.kind == "direct"]
    ix = np.concatenate(direct) if direct else np.zeros(0, np.int64)
    hi, lo = cycles_words(uniq[ix], window.resolution)
    q = float(window.resolution)

    def part(a: int, z: int) -> np.ndarray:
        vals = np.zeros(uniq.size, dtype=np.complex128)
        for _, ticks in window.chunks(a, z):
            s = t_c = None
            for g in groups:
                if g.kind == "comb":
                    if s is None:
                        t_c = ticks * q - 0.5 * w
                        s = t_c / (0.5 * w)
                    vals[g.members] += _probe_comb(ticks, window, g, s, eps, tol, nt)
                elif g.kind == "cluster":
                    if t_c is None:
                        t_c = ticks * q - 0.5 * w
                    vals[g.members] += _probe_cluster(ticks, window, g, t_c, eps, nt)
            if ix.size:
                vals[ix] += _probe_direct(ticks, hi, lo, nt)
        return vals

    # one pass over the window's photons, chunk by chunk (every group's sum is linear in
    # the photons): memory is bounded by the chunk setting, not by the window; a chunked
    # window's two halves in two threads
    parts = map_halves(window, part)
    vals = parts[0]
    for extra in parts[1:]:
        vals += extra
    out[:] = vals[inv] / float(window.exposure_s)
    return out
