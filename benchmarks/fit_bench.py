"""Time the component fit of the E.2.2 room scan: batched re-probe against exact direct sums.

The stream is the one ``fluxprobe bench --target e22`` builds (probing/scenes/room.json,
≈ 940k timestamps over 2 s); the band is its ``100:17e9`` band as :func:`fluxrec` resolves
it (0.3 Hz steps, α = 1/#frequencies).  The full exhaustive scan takes ~40 minutes, so the
band's scan is rebuilt where the fit needs it: the grid points within ``--half-bins``/W of
every true line of the scene (:meth:`Scene.detected_lines`: 1700 laser harmonics, the
ballast's ripple and mains lines), thresholded and kept with the scan's margin of 2 exactly
as :class:`probing.subbands.SubbandPost` does.  Only :func:`extract_components` is timed:

* ``after``: the default (the batched engine, :mod:`probing.reprobe`), on all lines;
* ``before``: every re-probe an exact direct sum (the fit before the batched engine), on
  the lowest ``--before-lines`` lines only (it costs ~57 ms per line on an idle core), with
  ``after`` on the same subset beside it; the full-band ``before`` is extrapolated
  linearly in the number of re-probed frequencies.

Usage::

    .venv/bin/python benchmarks/fit_bench.py [--before-lines 120] [--out docs/bench/fit-e22.json]
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import subprocess
import time
from importlib.resources import files

import numpy as np

from fluxprobe.probing.comb import comb_coefficients
from fluxprobe.probing.components import extract_components
from fluxprobe.probing.direct import probe_words
from fluxprobe.probing.kernel import window_kernel
from fluxprobe.probing.nufft import BandScan
from fluxprobe.probing.phase import cycles_words
from fluxprobe.probing.plan import parse_band, resolve_bands
from fluxprobe.probing.reprobe import probe_many
from fluxprobe.probing.simulate import load_scene
from fluxprobe.research.bench import E22_BANDS, E22_FMAX, e22_stream

LASER_HZ = 10_000_013  # room.json's repetition rate


def room_scan(stream, half_bins: float = 24.0, margin: int = 2) -> tuple[BandScan, int]:
    """The 100:17e9 band's scan near every true line; returns (scan, number of lines)."""
    band = next(
        b for b in resolve_bands(stream, [parse_band(s) for s in E22_BANDS]) if b.spec.fmin_hz > 0
    )
    scene = load_scene(str(files("fluxprobe.probing") / "scenes" / "room.json"))
    _, lines = scene.detected_lines(E22_FMAX)
    truth = sorted(f for f, _, _ in lines if band.own_lo_hz <= f <= band.fmax_grid_hz)
    w = stream.exposure_s
    start, step = band.start_hz, band.step_hz
    h = math.ceil(half_bins / float(step * w))
    ks = np.unique(
        np.concatenate(
            [
                np.arange(round((f - start) / step) - h, round((f - start) / step) + h + 1)
                for f in truth
            ]
        )
    )
    ks = ks[(ks >= 0) & (ks < band.count)]
    p = np.empty(ks.size, np.complex128)
    # laser harmonics: one comb over the harmonic index (probing.comb); the rest batched
    harm = np.empty(ks.size, np.int64)
    eps = np.empty(ks.size)
    for i, k in enumerate(ks.tolist()):
        f = start + k * step
        kh = round(f / LASER_HZ)
        harm[i] = kh
        eps[i] = float(f - kh * LASER_HZ)
    d_hz = (half_bins + 2.0) / w
    on = (harm >= 1) & (np.abs(eps) <= d_hz)
    cc = comb_coefficients(
        stream, LASER_HZ, k_lo=int(harm[on].min()), k_hi=int(harm[on].max()), d_hz=d_hz, nthreads=1
    )
    p[on] = cc.evaluate(harm[on], eps[on])
    p[~on] = probe_many(stream, band.frequency(ks[~on]))
    x = np.array(
        [float((start + k * step) * stream.exposure_ticks * stream.resolution) for k in ks.tolist()]
    )
    p -= (stream.n / w) * window_kernel(x)
    hit = np.flatnonzero(np.abs(p) ** 2 >= band.threshold_power)
    keep = np.unique(
        np.clip((hit[:, None] + np.arange(-margin, margin + 1)).ravel(), 0, ks.size - 1)
    )
    det = np.abs(p[keep]) ** 2 >= band.threshold_power
    empty = np.zeros(0)
    return BandScan(band, ks[keep], p[keep], det, empty, empty), len(truth)


def _subset(sc: BandScan, f_cut: float) -> BandScan:
    m = sc.band.frequency(sc.index) <= f_cut
    return BandScan(sc.band, sc.index[m], sc.coeff[m], sc.detected[m], sc.env_freq, sc.env_amp)


def _timed(fn):
    calls = {"seconds": 0.0, "frequencies": 0}

    def probe(f):
        t0 = time.perf_counter()
        out = fn(f)
        calls["seconds"] += time.perf_counter() - t0
        calls["frequencies"] += int(np.size(f))
        return out

    return probe, calls


def _fit(sc: BandScan, engine: str) -> dict:
    win = sc.band.window
    if engine == "direct":

        def exact(f):
            hi, lo = cycles_words(np.asarray(f, np.float64), win.resolution)
            return probe_words(win.ticks, hi, lo, win.exposure_s)

        probe, calls = _timed(exact)
    else:
        probe, calls = _timed(lambda f: probe_many(win, f))
    t0 = time.perf_counter()
    bc = extract_components(sc, reprobe=probe)
    secs = time.perf_counter() - t0
    return {
        "engine": engine,
        "fit_seconds": secs,
        "reprobe_seconds": calls["seconds"],
        "reprobed_frequencies": calls["frequencies"],
        "n_components": len(bc.components),
        "n_lines": sum(c.kind == "line" for c in bc.components),
        "components": bc.components,
    }


def _cores() -> int:
    import os

    return os.cpu_count() or 1


def _load() -> str:
    with open("/proc/loadavg") as fh:
        return fh.read().split()[0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--before-lines", type=int, default=120)
    ap.add_argument("--half-bins", type=float, default=24.0)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    t0 = time.perf_counter()
    stream = e22_stream()
    sc, n_truth = room_scan(stream, args.half_bins)
    build = time.perf_counter() - t0
    after = _fit(sc, "batched")
    cut = sc.band.frequency(sc.index[sc.detected])
    f_cut = float(
        np.sort(np.unique(np.round(cut / LASER_HZ)))[: args.before_lines][-1] * LASER_HZ
        + 0.5 * LASER_HZ
    )
    sub = _subset(sc, f_cut)
    sub_after = _fit(sub, "batched")
    sub_before = _fit(sub, "direct")
    same = [(c.kind, c.frequency) for c in sub_after["components"]] == [
        (c.kind, c.frequency) for c in sub_before["components"]
    ]
    diff = max(
        (
            abs(a.coefficient - b.coefficient)
            for a, b in zip(sub_after["components"], sub_before["components"])
        ),
        default=0.0,
    )
    per_f = sub_before["reprobe_seconds"] / max(sub_before["reprobed_frequencies"], 1)
    before_full = (
        after["fit_seconds"] - after["reprobe_seconds"] + per_f * after["reprobed_frequencies"]
    )
    rev = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    out = {
        "commit": rev,
        "machine": f"{platform.node()} {platform.machine()}, {_cores()} cores, load {_load()}",
        "M": stream.n,
        "true_lines_in_band": n_truth,
        "kept_points": int(sc.index.size),
        "detected": int(sc.detected.sum()),
        "build_seconds": build,
        "after": {k: v for k, v in after.items() if k != "components"},
        "subset_f_max_hz": f_cut,
        "subset_after": {k: v for k, v in sub_after.items() if k != "components"},
        "subset_before": {k: v for k, v in sub_before.items() if k != "components"},
        "subset_same_components": same,
        "subset_max_coefficient_difference_over_dc": diff / (stream.n / stream.exposure_s),
        "direct_seconds_per_frequency": per_f,
        "before_extrapolated_fit_seconds": before_full,
    }
    text = json.dumps(out, indent=2)
    if args.out:
        with open(args.out, "w") as fh:
            fh.write(text + "\n")
    print(text)  # noqa: T201 (a script)


if __name__ == "__main__":
    main()
