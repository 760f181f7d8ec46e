"""Figures: spectra with CFAR thresholds, flux functions at several timescales.

matplotlib is imported lazily with the Agg backend (no display needed).
"""

from __future__ import annotations

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_spectrum(scan_result, path, *, truth_lines=None, title="Flux spectrum"):
    """One panel per band: max-pooled |2 p_f| envelope, CFAR threshold, fitted components.

    Parameters
    ----------
    scan_result : probing.scan.ScanResult
    truth_lines : list of (f, a, φ), optional
        Ground truth (simulations) drawn as open circles.
    """
    plt = _plt()
    scans = scan_result.scans
    nb = len(scans)
    fig, axes = plt.subplots(nb, 1, figsize=(11, 3.2 * nb), squeeze=False)
    for i, (ax, sc) in enumerate(zip(axes[:, 0], scans)):
        band = sc.band
        ax.semilogy(
            sc.env_freq,
            np.maximum(sc.env_amp, 1e-3),
            lw=0.6,
            color="0.45",
            label="|2p_f| (max-pooled)",
        )
        ax.axhline(
            band.threshold_amplitude,
            color="tab:red",
            lw=1,
            ls="--",
            label=f"CFAR threshold (α={band.alpha:.2g})",
        )
        comps = [c for b, c in scan_result.components if b == i]
        if comps:
            ax.semilogy(
                [c.frequency for c in comps],
                [c.amplitude for c in comps],
                "o",
                ms=3,
                color="tab:blue",
                label=f"components ({len(comps)})",
            )
        if truth_lines is not None:
            lo, hi = float(band.start_hz), band.fmax_grid_hz
            tl = [(f, a) for f, a, _ in truth_lines if lo <= f <= hi]
            if tl:
                f, a = zip(*tl)
                ax.semilogy(f, a, "o", mfc="none", ms=6, color="tab:green", mew=0.8, label="truth")
        ax.set_xlim(float(band.start_hz), band.fmax_grid_hz)
        if band.fmax_grid_hz / float(band.start_hz) > 1e3:
            ax.set_xscale("log")
        ax.set_ylim(bottom=max(1e-2, band.threshold_amplitude / 30))
        ax.set_xlabel("frequency (Hz)")
        ax.set_ylabel("amplitude (photons/s)")
        ax.set_title(
            f"band {band.spec} — step {float(band.step_hz):.3g} Hz, window {band.window_s:g} s, "
            f"{band.count:,} frequencies, {band.window.n:,} timestamps",
            fontsize=9,
        )
        ax.legend(fontsize=7, loc="upper right")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_timescales(
    flux,
    path,
    *,
    windows,
    center_s,
    cutoffs_hz,
    exposure_s,
    truth=None,
    n=10_000,
    title="Reconstructed flux",
):
    """Flux at several timescales (seed Fig. 1 / E.2.1): one panel per window.

    Parameters
    ----------
    flux : probing.flux.FluxFunction
    windows : list of float
        Window lengths (s). A window ≥ the exposure starts at 0; shorter ones are centred at
        ``center_s``.
    cutoffs_hz : list of float
        Low-pass cutoff per window (anti-aliasing of the plot, as in E.2.1).
    truth : callable(t) -> flux, optional
        Ground truth, drawn dashed.
    """
    plt = _plt()
    fig, axes = plt.subplots(len(windows), 1, figsize=(11, 2.6 * len(windows)), squeeze=False)
    for ax, w, fc in zip(axes[:, 0], windows, cutoffs_hz):
        start = 0.0 if w >= exposure_s else center_s - w / 2
        off = np.linspace(0.0, w, n)
        lp = flux.lowpass(fc)
        y = lp.evaluate(off, origin=start)
        unit, scale = _time_unit(w)
        ax.plot(
            off * scale,
            y,
            lw=0.8,
            color="tab:blue",
            label=f"probing (≤ {fc:.3g} Hz, {lp.n_components} comps)",
        )
        if truth is not None:
            yt = truth(start + off, fc)
            ax.plot(off * scale, yt, lw=0.8, ls="--", color="tab:orange", label="truth")
        ax.set_xlabel(f"time − {start:.9g} s ({unit})")
        ax.set_ylabel("photons/s")
        ax.set_title(f"window {w:g} s", fontsize=9)
        ax.legend(fontsize=7, loc="upper right")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _time_unit(w):
    for unit, scale in (("s", 1.0), ("ms", 1e3), ("µs", 1e6), ("ns", 1e9), ("ps", 1e12)):
        if w * scale >= 1.0:
            last = (unit, scale)
            if w * scale < 1000:
                return unit, scale
    return last
