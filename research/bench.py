"""Error against run time of the probing engines (the report behind ``fluxprobe bench``).

For each problem size (M timestamps over a window, N frequencies in one band) and each
engine setting, :func:`run_case` measures

* the wall time of scanning the whole band (with CFAR thresholding, as in production);
* the error of ``p_f`` against the exact direct sum at sampled frequencies — from the
  first, middle and last chunk of the band, where rounding drift of the rotating weights is
  largest — in units of the noise level √M/W (Proposition 3): ``err_max``, ``err_median``.

Peers are measured on the same events and frequencies: the numpy direct sum (exact phases,
timed on a subset and extrapolated when M·N is large), the naive float64-seconds sum a user
would write (``exp(−2πi·f·t)``), and astropy's fast Lomb–Scargle when astropy is installed.
"""

from __future__ import annotations

import dataclasses
import math
import time
from concurrent.futures import ThreadPoolExecutor
from importlib.resources import files
from typing import Any

import numpy as np
import numpy.typing as npt

from fluxprobe.probing.adaptive import adaptive_fluxrec
from fluxprobe.probing.components import extract_components, unmatched
from fluxprobe.probing.direct import probe_words
from fluxprobe.probing.kernel import window_kernel
from fluxprobe.probing.nufft import (
    NufftSettings,
    _thread_plan,
    _upsampfac,
    auto_sub_band,
    band_chunks,
    scan_band,
    scan_chunk,
)
from fluxprobe.probing.nufft32 import tier_pays, warm_plan
from fluxprobe.probing.parallel import DaskExecutor, Executor, ThreadExecutor
from fluxprobe.probing.phase import TWO64, TWO128, phase_words, split_word, word_to_radians
from fluxprobe.probing.plan import Band, parse_band, resolve_bands
from fluxprobe.probing.stream import Stream
from fluxprobe.probing.subbands import MEASURE_MAX_B
from fluxprobe.probing.tolerance import achievable

__all__ = ["make_case", "run_case", "engine_grid", "pareto", "plain_scan", "tiers_against_plain"]


def make_case(
    m: int, n: int, *, window_s: float = 0.1, q: float = 4e-12, seed: int = 0, fmin: float = 5e9
) -> tuple[Stream, Band]:
    """A uniform random stream of m timestamps and a band of ≈n frequencies at 0.6/W."""
    rng = np.random.default_rng(seed)
    n_w = round(window_s / q)
    s = Stream(np.sort(rng.integers(0, n_w, m)), q, window_s)
    step = 0.6 / s.exposure_s
    fmax = min(fmin + (n - 1) * step, s.nyquist_hz)
    band = resolve_bands(s, [parse_band(f"{fmin!r}:{fmax!r}")])[0]
    return s, band


def _reference_samples(band: Band, idx: npt.ArrayLike) -> np.ndarray:
    """Exact direct sums at grid indices ``idx`` (words formed per index, exactly)."""
    win = band.window
    words = [(band.start_word + int(k) * band.step_word) % TWO128 for k in np.ravel(idx)]
    hi = np.array([w >> 64 for w in words], dtype=np.uint64)
    lo = np.array([w & (TWO64 - 1) for w in words], dtype=np.uint64)
    return probe_words(win.ticks, hi, lo, win.exposure_s)


def _accuracy(
    band: Band, settings: NufftSettings, rng: np.random.Generator, per_chunk: int = 32
) -> tuple[float, float]:
    """Max/median |p − p_exact| / (√M/W) at sampled indices of the first/middle/last chunk."""
    allb = dataclasses.replace(band, alpha=0.999999)
    chunks = band_chunks(allb, settings)
    pick = sorted({0, len(chunks) // 2, len(chunks) - 1})
    errs = []
    noise = math.sqrt(band.window.n) / band.window.exposure_s
    for ci in pick:
        s0, s1 = chunks[ci]
        part = scan_chunk(allb, settings, s0, s1)
        if part.index.size == 0:
            continue
        sel = rng.choice(part.index.size, size=min(per_chunk, part.index.size), replace=False)
        idx = part.index[sel]
        ref = _reference_samples(allb, idx)
        # the scan removes the DC lobe; so must the reference
        w_exact = band.window.exposure_ticks * band.window.resolution
        x = float(band.start_hz * w_exact) + idx * float(band.step_hz * w_exact)
        lobe = x < 1e3 * math.sqrt(band.window.n) / math.pi + 10.0
        ref[lobe] -= band.window.n / band.window.exposure_s * window_kernel(x[lobe])
        errs.append(np.abs(part.coeff[sel] - ref) / noise)
    e = np.concatenate(errs) if errs else np.array([np.nan])
    return float(np.max(e)), float(np.median(e))


def run_case(
    stream: Stream,
    band: Band,
    settings: NufftSettings,
    *,
    workers: int = 1,
    repeats: int = 1,
    seed: int = 0,
    max_direct_work: float = 3e8,
    executor: str = "threads",
) -> dict:
    """Time and error of one engine setting on one problem.

    Direct-sum engines (``direct``, ``opencl``) cost M·N; beyond ``max_direct_work``
    elements they are timed on the band's first ``max_direct_work/M`` frequencies and the
    time is extrapolated linearly (marked ``extrapolated``).
    """
    rng = np.random.default_rng(seed)
    times = []
    if executor == "processes":
        ex: DaskExecutor | ThreadExecutor = DaskExecutor("local", workers=workers, processes=True)
    else:
        ex = ThreadExecutor(workers)
    timed = band
    extrapolated = False
    if settings.engine != "nufft" and stream.n * band.count > max_direct_work:
        timed = dataclasses.replace(band, count=max(1024, int(max_direct_work / stream.n)))
        extrapolated = True
    try:
        for _ in range(repeats):
            t0 = time.perf_counter()
            scan_band(timed, settings, executor=ex)
            times.append(time.perf_counter() - t0)
    finally:
        ex.close()
    err_max, err_med = _accuracy(timed, settings, rng)
    secs = float(np.median(times)) * band.count / timed.count
    return {
        **settings.describe(),
        "workers": workers,
        "executor": executor,
        "M": stream.n,
        "N": band.count,
        "seconds": secs,
        "ns_per_frequency": secs / band.count * 1e9,
        "err_max": err_max,
        "err_median": err_med,
        "repeats": repeats,
        "extrapolated": extrapolated,
    }


def peer_numpy_exact(stream: Stream, band: Band, *, budget_s: float = 5.0) -> dict:
    """The numpy direct sum with exact phases, timed on a subset and extrapolated."""
    k = 256
    while True:
        idx = np.arange(min(k, band.count))
        t0 = time.perf_counter()
        _reference_samples(band, idx)
        dt = time.perf_counter() - t0
        if dt > 0.5 or idx.size == band.count or k > 1 << 20:
            break
        k *= 4
    per = dt / idx.size
    total = per * band.count
    return {
        "engine": "numpy-direct-exact",
        "M": stream.n,
        "N": band.count,
        "seconds": total,
        "ns_per_frequency": per * 1e9,
        "err_max": 0.0,
        "err_median": 0.0,
        "extrapolated": idx.size < band.count,
    }


def peer_numpy_float_seconds(stream: Stream, band: Band, rng: np.random.Generator) -> dict:
    """What a user would write: ``sum(exp(−2πi f t))`` with t in float64 seconds."""
    idx = np.sort(rng.choice(band.count, size=min(64, band.count), replace=False))
    f = band.frequency(idx)
    t = stream.ticks.astype(np.float64) * stream.resolution_s
    t0 = time.perf_counter()
    got = np.array([np.exp(-2j * np.pi * fi * t).sum() for fi in f]) / stream.exposure_s
    per = (time.perf_counter() - t0) / idx.size
    ref = _reference_samples(band, idx)
    noise = math.sqrt(stream.n) / stream.exposure_s
    e = np.abs(got - ref) / noise
    return {
        "engine": "numpy-float64-seconds",
        "M": stream.n,
        "N": band.count,
        "seconds": per * band.count,
        "ns_per_frequency": per * 1e9,
        "err_max": float(e.max()),
        "err_median": float(np.median(e)),
        "extrapolated": True,
    }


def peer_astropy(stream: Stream, band: Band, rng: np.random.Generator) -> dict | None:
    """astropy's fast Lomb–Scargle (Press & Rybicki), if astropy is installed."""
    try:
        from astropy.timeseries import LombScargle  # deferred: optional (the bench extra)
    except Exception:
        return None
    t = stream.ticks.astype(np.float64) * stream.resolution_s
    n = min(band.count, 1 << 20)
    f = band.frequency(np.arange(n))
    y = np.ones_like(t)
    t0 = time.perf_counter()
    LombScargle(t, y, fit_mean=False, center_data=False, normalization="psd").power(
        f, method="fast"
    )
    per = (time.perf_counter() - t0) / n
    return {
        "engine": "astropy-lombscargle-fast",
        "M": stream.n,
        "N": band.count,
        "seconds": per * band.count,
        "ns_per_frequency": per * 1e9,
        "err_max": None,
        "err_median": None,
        "extrapolated": n < band.count,
        "note": "power only (no phase); not comparable in error",
    }


def engine_grid(quick: bool, opencl_ok: bool) -> list[tuple[NufftSettings, int, str]]:
    """Engine settings × worker counts × executors to measure: tolerance, sub-band size,
    upsampling, batching (``n_trans``) and threads vs processes for the NUFFT; float64 vs
    fixed point for OpenCL."""
    grid = []
    eps_list = [1e-6, 1e-9] if quick else [1e-6, 1e-9, 1e-12]
    sub_list = [0] if quick else [0, 1 << 14, 1 << 16, 1 << 18, 1 << 20]
    ups = [0.0] if quick else [1.25, 2.0]
    for eps in eps_list:
        for sb in sub_list:
            for up in ups:
                if up == 1.25 and eps < 1e-9:
                    continue
                for w in [2] if quick else [1, 2]:
                    grid.append(
                        (
                            NufftSettings(engine="nufft", eps=eps, sub_band=sb, upsampfac=up),
                            w,
                            "threads",
                        )
                    )
    if not quick:
        for sb in (1 << 14, 1 << 16):  # small bands batched
            grid.append((NufftSettings(eps=1e-9, sub_band=sb, n_trans=4), 2, "threads"))
        grid.append((NufftSettings(eps=1e-9), 2, "processes"))
    if opencl_ok:
        for prec in ("float64", "fixed"):
            grid.append(
                (
                    NufftSettings(engine="opencl", opencl_precision=prec, direct_block=1 << 14),
                    1,
                    "threads",
                )
            )
    return grid


def pareto(rows: list[dict], *, x: str = "seconds", y: str = "err_max") -> list[dict]:
    """Rows not dominated in (``x``, ``y``), both smaller-is-better; sorted by ``x``."""
    ok = [r for r in rows if r.get(x) is not None and r.get(y) is not None]
    front = []
    for r in ok:
        if not any(o[x] <= r[x] and o[y] <= r[y] and (o[x] < r[x] or o[y] < r[y]) for o in ok):
            front.append(r)
    return sorted(front, key=lambda r: r[x])


# ---------------------------------------------------------------------------------------
# E.2.2: the room-scale scan (seed E.2.2: 940k timestamps over 2 s, 100 Hz – 17 GHz)

E22_BANDS = ("0:100:0.5", "100:17e9")
E22_FMAX = 17e9


def e22_stream() -> Stream:
    """The simulated room-scale scene (probing/scenes/room.json): ≈ 940k timestamps, 2 s."""
    from fluxprobe.probing.simulate import load_scene, simulate  # deferred: heavy (pulls scipy)

    return simulate(load_scene(str(files("fluxprobe.probing") / "scenes" / "room.json")))


def e22_exhaustive(
    stream: Stream, *, fraction: float = 1.0, executor: Executor | None = None
) -> tuple[dict, dict | None]:
    """Time the exhaustive E.2.2 plan (``fraction`` < 1: a balanced slice of the 17 GHz band,
    starting at 8 GHz, timed and extrapolated linearly).  Returns ``(row, RESULT dict or
    None)``; the result is only returned for a full run."""
    from fluxprobe.probing.scan import fluxrec  # deferred: heavy (pulls finufft)

    if not 0 < fraction <= 1:
        raise ValueError("fraction must be in (0, 1]")
    specs = [parse_band(b) for b in E22_BANDS]
    full = sum(b.count for b in resolve_bands(stream, specs))
    if fraction < 1:
        lo = 8e9
        specs = [parse_band(f"{lo!r}:{lo + fraction * (E22_FMAX - 100):.6f}")]
    t0 = time.perf_counter()
    res = fluxrec(stream, specs, alpha=1.0 / full if fraction < 1 else None, executor=executor)
    secs = time.perf_counter() - t0
    probed = sum(b.count for b in res.bands)
    fit = sum(b.get("fit_seconds", 0.0) for b in res.band_stats)
    row = {
        "engine": "nufft",
        "case": "E.2.2 exhaustive",
        "M": stream.n,
        "N": full,
        "seconds": secs * full / probed,
        "fit_seconds": fit * full / probed,
        "ns_per_frequency": secs / probed * 1e9,
        "n_components": len(res.components),
        "extrapolated": fraction < 1,
        "fraction": fraction,
        "err_max": None,
        "err_median": None,
    }
    return row, (res.to_dict() if fraction == 1 else None)


def strong_components(result: dict, factor: float = 1.5) -> list[dict]:
    """Components of a RESULT dict with at least ``factor``× their band's threshold energy."""
    thr = [b["threshold_energy"] for b in result["bands"]]
    return [c for c in result["components"] if c["energy"] >= factor * thr[c["band"]]]


def recall(
    found_hz: npt.ArrayLike, reference: list[dict], tol_hz: float
) -> tuple[int, int, list[float]]:
    """How many reference components have a found frequency within ``tol_hz``."""
    ref = [c["frequency"] for c in reference]
    miss = unmatched(found_hz, ref, tol_hz)
    missed = [f for f, m in zip(ref, miss) if m]
    return len(reference) - len(missed), len(reference), missed


def e22_adaptive(
    stream: Stream, *, executor: Executor | None = None, reference: dict | None = None
) -> dict:
    """Time the adaptive plan up to 17 GHz; with an exhaustive RESULT dict, its recall of
    the exhaustive scan's components with ≥ 1.5× threshold energy."""
    t0 = time.perf_counter()
    res = adaptive_fluxrec(stream, E22_FMAX, executor=executor)
    secs = time.perf_counter() - t0
    rep = res.engine["adaptive"]
    row = {
        "engine": "adaptive",
        "case": "E.2.2 adaptive",
        "M": stream.n,
        "N": rep["frequencies_probed"],
        "seconds": secs,
        "ns_per_frequency": secs / max(rep["frequencies_probed"], 1) * 1e9,
        "n_components": len(res.components),
        "stage_seconds": rep["stage_seconds"],
        "fraction_skipped": rep["fraction_skipped"],
        "err_max": None,
        "err_median": None,
        "fundamentals": rep["fundamentals"],
    }
    if reference is not None:
        strong = strong_components(reference)
        hit, total, missed = recall(
            [c.frequency for _, c in res.components], strong, 1.0 / stream.exposure_s
        )
        row.update(
            recall=hit / max(total, 1), strong_reference=total, found=hit, missed_hz=missed[:50]
        )
    return row


# ---------------------------------------------------------------------------------------
# The plain banded finufft scan: the reference of the exhaustive targets (issue 15)


def plain_scan(
    band: Band,
    *,
    workers: int = 2,
    eps: float = 1e-9,
    upsampfac: float | None = None,
    sub_band: int = 0,
    per_chunk: int | None = None,
) -> tuple[float, np.ndarray]:
    """A plain banded finufft scan of ``band``, as a user would write it on our phase words:
    double precision, finufft's default options (σ, FFTW_ESTIMATE), the same sub-band size
    and chunks as :func:`probing.nufft.scan_band` on ``workers`` threads, one plan and one
    ``setpts`` per chunk, exact weights ``e^{−2πi f_c τ}`` from the phase words for every
    sub-band, and ``|p|² ≥ thr`` in numpy.  No rotated weights, no scratch reuse, no FFTW
    measuring, no σ choice (``upsampfac`` overrides finufft's, for a second reference), no
    float32.  ``per_chunk``: sub-bands per chunk (:func:`probing.nufft.band_chunks`).
    Returns ``(seconds, detected grid indices)``."""
    import finufft  # deferred: heavy (finufft, a native library)

    settings = NufftSettings(eps=eps, sub_band=sub_band)
    win = band.window
    ticks = win.ticks
    b = settings.block_size(band.count, win.n)
    thr = band.threshold_power

    def chunk(s0: int, s1: int) -> np.ndarray:
        x = word_to_radians(phase_words(ticks, *split_word(band.step_word)))
        opts: dict[str, Any] = {} if upsampfac is None else {"upsampfac": upsampfac}
        e = achievable(eps, b, "double", upsampfac or 0.0)  # the engine's floor rule too
        plan = finufft.Plan(1, (b,), eps=e, isign=-1, dtype="complex128", nthreads=1, **opts)
        plan.setpts(x)
        hits = []
        for s in range(s0, s1):
            k0 = s * b
            centre = split_word(band.start_word + (k0 + b // 2) * band.step_word)
            c = np.exp(-1j * word_to_radians(phase_words(ticks, *centre))) / win.exposure_s
            p = plan.execute(c)[: min(b, band.count - k0)]
            hits.append(k0 + np.flatnonzero(p.real**2 + p.imag**2 >= thr))
        return np.concatenate(hits)

    t0 = time.perf_counter()
    with ThreadPoolExecutor(workers) as pool:
        parts = list(pool.map(lambda c: chunk(*c), band_chunks(band, settings, per_chunk)))
    return time.perf_counter() - t0, np.sort(np.concatenate(parts))


def tiers_against_plain(
    band: Band,
    *,
    workers: int = 2,
    repeats: int = 1,
    case: str = "",
    fftw32: str = "auto",
    scans: dict | None = None,
    plain_sigma: float | None = None,
    sub_band: int = 0,
    per_chunk: int | None = None,
) -> list[dict]:
    """Time the plain scan, the double-precision scan and the float32 detection tier on the
    same band, interleaved (``repeats`` rounds, medians), and compare their detections.

    Rows: one per scan, with ``seconds`` (median), ``vs_plain`` (its median over the plain
    scan's median of the same run), ``cpu_seconds`` / ``cpu_vs_plain`` (the same for the
    process's CPU time, user + system, all threads: less sensitive than wall time to
    other processes on a shared machine), ``n_detected`` and, for the two tiers,
    ``same_detections`` (the detected grid indices equal the double scan's).  ``fftw32``:
    the tier's FFTW setting (a slice of a large band passes the full band's "measure");
    its one-time planning is done before the timed runs and reported as ``plan_seconds``.
    ``scans``: a dict that receives the last double and float32 :class:`BandScan`.
    ``plain_sigma``: also time the plain scan with this σ (a row ``nufft-plain-sigma``).
    The shared VM's load drifts within minutes, so use several short rounds rather than
    one long one.  ``sub_band``: B for every scan (0: auto for this band; a slice of a
    large band passes the full band's).  ``per_chunk``: sub-bands per chunk for every scan
    (default: the band's rule; a slice of a large band passes the full band's chunk size,
    capped so that every worker gets a chunk).
    """
    s32 = NufftSettings(precision="float32", sub_band=sub_band)
    if tier_pays(band, s32):  # fftw32 is the tier's; where it does not run, the double's
        s32 = NufftSettings(precision="float32", fftw=fftw32, sub_band=sub_band)
    plan_seconds = warm_plan(band, s32)
    d = NufftSettings(  # the double scan's plan, FFTW-measured where its auto rule says so
        sub_band=sub_band, precision="float64"
    )
    b = d.block_size(band.count, band.window.n)
    measure = band.count >= 2e8 and b <= MEASURE_MAX_B
    _thread_plan(b, d.eps, _upsampfac(d, band.window.n, b), 1, measure, 1)
    times: dict[str, list[float]] = {"plain": [], "float64": [], "float32": []}
    if plain_sigma:
        times["plain_sigma"] = []
    cpu: dict[str, list[float]] = {k: [] for k in times}
    det: dict[str, np.ndarray] = {}
    stats: dict = {}

    def run(name: str) -> None:
        c0 = time.process_time()  # every thread of this process: the scan's CPU seconds
        if name.startswith("plain"):
            sigma = plain_sigma if name == "plain_sigma" else None
            secs, det[name] = plain_scan(
                band, workers=workers, upsampfac=sigma, sub_band=sub_band, per_chunk=per_chunk
            )
            times[name].append(secs)
            cpu[name].append(time.process_time() - c0)
            return
        ex = ThreadExecutor(workers)
        t0 = time.perf_counter()
        sc = scan_band(band, s32 if name == "float32" else d, executor=ex, per_chunk=per_chunk)
        times[name].append(time.perf_counter() - t0)
        cpu[name].append(time.process_time() - c0)
        det[name] = sc.index[sc.detected]
        if name == "float32":
            stats.update(sc.stats)
        if scans is not None:
            scans[name] = sc

    names = list(times)
    for r in range(repeats):  # the order rotates, so that a drifting load hits each alike
        for name in names[r % len(names) :] + names[: r % len(names)]:
            run(name)
    plain = float(np.median(times["plain"]))
    plain_cpu = float(np.median(cpu["plain"]))
    rows = []
    for name, ts in times.items():
        secs = float(np.median(ts))
        row = {
            "engine": {"plain": "nufft-plain", "plain_sigma": "nufft-plain-sigma"}.get(
                name, "nufft"
            ),
            "precision": "float64" if name.startswith("plain") else name,
            "case": case,
            "M": band.window.n,
            "N": band.count,
            "workers": workers,
            "seconds": secs,
            "seconds_all": ts,
            "ns_per_frequency": secs / band.count * 1e9,
            "vs_plain": secs / plain,
            "cpu_seconds": float(np.median(cpu[name])),
            "cpu_seconds_all": cpu[name],
            "cpu_vs_plain": float(np.median(cpu[name])) / plain_cpu,
            "n_detected": int(det[name].size),
            "repeats": repeats,
            "err_max": None,
            "err_median": None,
        }
        row["sub_band"] = d.block_size(band.count, band.window.n)
        if name == "plain_sigma":
            row["upsampfac"] = plain_sigma
        if name != "plain":
            row["same_detections"] = bool(np.array_equal(det[name], det["float64"]))
            row["same_detections_as_plain"] = bool(np.array_equal(det[name], det["plain"]))
        if name == "float32":
            row.update(tier=stats, plan_seconds=plan_seconds, fftw=fftw32)
        rows.append(row)
    return rows


def e22_slice_band(stream: Stream, fraction: float) -> tuple[Band, int]:
    """The contiguous slice ``[8 GHz, 8 GHz + fraction·(17 GHz − 100 Hz)]`` of the E.2.2 high
    band, on the full plan's grid step and with the full plan's α (1/all frequencies), so
    that its sub-bands and threshold are those of the whole run; and the full plan's
    number of frequencies."""
    specs = [parse_band(b) for b in E22_BANDS]
    full = sum(b.count for b in resolve_bands(stream, specs))
    lo = 8e9
    spec = parse_band(f"{lo!r}:{lo + fraction * (E22_FMAX - 100):.6f}")
    return resolve_bands(stream, [spec], alpha=1.0 / full)[0], full


def e22_exhaustive_tiers(
    stream: Stream, *, fraction: float, repeats: int = 1, plain_sigma: float | None = 1.25
) -> list[dict]:
    """E.2.2 exhaustive, scan engines on a slice (:func:`e22_slice_band`): the plain scan,
    the double scan and the float32 tier timed in the same run (:func:`tiers_against_plain`,
    extrapolated linearly to the full plan), then the fitting stage on the tier's
    detections, extrapolated the same way and added to the tier's scan (a last row).

    The slice is cut into chunks of the full band's size (``anchor`` sub-bands, the full
    band having ≥ 8·anchor of them), fewer only so that each of the 2 workers gets one:
    by the band's own rule a 16-sub-band slice would get chunks of 2, and every scan would
    pay its per-chunk costs (points, sorting, exact anchors) 8× as often as in the run it
    stands for."""
    band, full = e22_slice_band(stream, fraction)
    sub_band = auto_sub_band(stream.n, full)  # the full band's B, whatever the slice's size
    n_sub = -(-band.count // sub_band)
    per_chunk = max(1, min(NufftSettings().anchor, -(-n_sub // 2)))
    scans: dict = {}
    scale = full / band.count
    rows = tiers_against_plain(
        band,
        repeats=repeats,
        case="E.2.2 exhaustive scan (slice)",
        fftw32="measure",
        scans=scans,
        plain_sigma=plain_sigma,
        sub_band=sub_band,
        per_chunk=per_chunk,
    )
    for r in rows:
        r.update(
            per_chunk=per_chunk,
            N=full,
            seconds=r["seconds"] * scale,
            cpu_seconds=r["cpu_seconds"] * scale,
            slice_seconds=r["seconds"],
            slice_frequencies=band.count,
            fraction=fraction,
            extrapolated=True,
        )
    # the fitting stage on the float32 tier's detections (scan.fluxrec's _collect)
    t0 = time.perf_counter()
    comps = extract_components(scans["float32"]).components
    fit = time.perf_counter() - t0
    f32 = next(r for r in rows if r["precision"] == "float32")
    plain = next(r for r in rows if r["engine"] == "nufft-plain")
    rows.append(
        {
            "engine": "nufft",
            "precision": "float32",
            "case": "E.2.2 exhaustive plan, scan + fitting (slice)",
            "M": stream.n,
            "N": full,
            "seconds": f32["seconds"] + fit * scale,
            "fit_seconds": fit * scale,
            "vs_plain": (f32["seconds"] + fit * scale) / plain["seconds"],
            "n_components": len(comps),
            "slice_fit_seconds": fit,
            "extrapolated": True,
            "fraction": fraction,
            "err_max": None,
            "err_median": None,
            "ns_per_frequency": (f32["seconds"] + fit * scale) / full * 1e9,
        }
    )
    return rows
