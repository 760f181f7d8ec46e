"""Figures: spectra with CFAR thresholds, flux functions at several timescales.

matplotlib is imported lazily with the Agg backend (no display needed).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

import numpy as np

from fluxprobe.errors import InputError
from fluxprobe.probing.display import timescale_windows as tw
from fluxprobe.probing.flux import FluxFunction

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from fluxprobe.probing.scan import ScanResult

#: a spectrum panel (:func:`result_panels`): band span, envelope, threshold, components
Panel = dict[str, Any]
#: true lines of a simulation: (frequency Hz, amplitude photons/s, phase rad)
Lines = Sequence[tuple[float, float, float]]
#: ground truth of a panel: flux (photons/s) at times t (s) under the panel's cutoff (Hz)
Truth = Callable[[np.ndarray, float], np.ndarray]


def _plt() -> ModuleType:
    import matplotlib  # deferred: heavy (matplotlib), plots only

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # deferred: heavy (matplotlib), plots only

    return plt


def plot_spectrum(
    scan_result: ScanResult,
    path: str | Path,
    *,
    truth_lines: Lines | None = None,
    title: str = "Flux spectrum",
) -> None:
    """One panel per band: max-pooled |2 p_f| envelope, CFAR threshold, fitted components.

    Parameters
    ----------
    scan_result : probing.scan.ScanResult
    truth_lines : list of (f, a, φ), optional
        Ground truth (simulations) drawn as open circles.
    """
    panels = []
    for i, sc in enumerate(scan_result.scans):
        band = sc.band
        comps = [c for b, c in scan_result.components if b == i]
        panels.append(
            {
                "lo": float(band.start_hz),
                "hi": band.fmax_grid_hz,
                "env_freq": sc.env_freq,
                "env_amp": sc.env_amp,
                "threshold": band.threshold_amplitude,
                "alpha": band.alpha,
                "comps": [(c.frequency, c.amplitude) for c in comps],
                "title": f"band {band.spec} — step {float(band.step_hz):.3g} Hz, window "
                f"{band.window_s:g} s, {band.count:,} frequencies, {band.window.n:,} timestamps",
            }
        )
    _draw_spectrum(panels, path, truth_lines=truth_lines, title=title)


def result_panels(result: dict[str, Any]) -> list[Panel]:
    """Spectrum panels of a saved RESULT.json: its ``spectrum`` envelopes per band with
    the bands' CFAR thresholds and components; a result without envelopes (known
    frequencies) gives one panel of its components over their noise level."""
    comps = result.get("components", [])
    bands = result.get("bands", [])
    panels = []
    for sp in result.get("spectrum") or []:
        i = int(sp["band"])
        b = bands[i] if i < len(bands) else {}
        f = np.asarray(sp["frequency"], dtype=np.float64)
        mine = [(c["frequency"], c["amplitude"]) for c in comps if c.get("band") == i]
        panels.append(
            {
                "lo": float(b.get("fmin", f[0] if f.size else 0.0)),
                "hi": float(b.get("fmax", f[-1] if f.size else 1.0)),
                "env_freq": f,
                "env_amp": np.asarray(sp["amplitude"], dtype=np.float64),
                "threshold": float(sp.get("threshold", b.get("threshold", 0.0))),
                "alpha": b.get("alpha"),
                "comps": mine,
                "title": f"band {b.get('spec', i)} — step {b.get('step', float('nan')):.3g} Hz, "
                f"window {b.get('window', float('nan')):g} s, "
                f"{b.get('n_frequencies', 0):,} frequencies, {b.get('n_timestamps', 0):,} "
                "timestamps",
            }
        )
    if not panels and comps:
        f = np.array([c["frequency"] for c in comps], np.float64)
        noise = result.get("noise_level")
        panels.append(
            {
                "lo": min(f),
                "hi": max(f),
                "env_freq": None,
                "env_amp": None,
                "threshold": None,
                "noise": noise,
                "alpha": None,
                "comps": [(c["frequency"], c["amplitude"]) for c in comps],
                "title": f"{len(comps)} probed frequencies ({result.get('method', '')})",
            }
        )
    return panels


def plot_result_spectrum(
    result: dict[str, Any], path: str | Path, *, title: str | None = None
) -> None:
    """The spectrum of a saved RESULT.json (see :func:`result_panels`) to ``path``."""
    panels = result_panels(result)
    if not panels:
        raise InputError("result has neither a spectrum nor components to plot")
    _draw_spectrum(panels, path, title=title or _result_title(result))


MAX_SPECTRUM_PANELS = 4


def _fold_narrow(panels: list[Panel], keep: int = MAX_SPECTRUM_PANELS - 1) -> list[Panel]:
    """At most ``keep + 1`` panels: the ``keep`` widest bands each in their own, in their
    order, and every narrower one (an adaptive plan's zooms and comb harmonics, often
    dozens) folded into one panel on a log axis — each band's envelope and CFAR threshold
    drawn over its own span.  One panel per band made an adaptive result on a real file
    67 panels tall and ``plot`` take ~90 s in matplotlib's layout."""
    if len(panels) <= keep + 1:
        return panels
    widest = sorted(range(len(panels)), key=lambda i: panels[i]["hi"] - panels[i]["lo"])[-keep:]
    mine = [panels[i] for i in sorted(widest)]
    rest = [pn for i, pn in enumerate(panels) if i not in widest]
    nan = np.array([np.nan])
    env = [pn for pn in rest if pn["env_freq"] is not None and len(pn["env_freq"])]
    segs = [(pn["lo"], pn["hi"], pn["threshold"]) for pn in rest if pn["threshold"]]
    lo, hi = min(pn["lo"] for pn in rest), max(pn["hi"] for pn in rest)
    n_f = sum(len(pn["env_freq"]) for pn in env)
    mine.append(
        {
            "lo": lo,
            "hi": hi,
            "env_freq": np.concatenate([x for pn in env for x in (pn["env_freq"], nan)])
            if env
            else None,
            "env_amp": np.concatenate([x for pn in env for x in (pn["env_amp"], nan)])
            if env
            else None,
            "threshold": None,
            "thresholds": segs,
            "alpha": None,
            "comps": [c for pn in rest for c in pn["comps"]],
            "title": f"{len(rest)} narrower bands between {lo:.6g} and {hi:.6g} Hz "
            f"({n_f:,} envelope points), each with its CFAR threshold",
            "log_x": lo > 0 and hi / lo > 3,
        }
    )
    return mine


def _result_title(result: dict[str, Any]) -> str:
    src = result.get("exposure_source") or "unknown"
    ch = result.get("channels")
    chs = "channels " + ", ".join(map(str, ch)) if ch else "channels: not recorded"
    return (
        f"{result.get('input', 'result')}: dc {result.get('dc', float('nan')):.5g} photons/s, "
        f"exposure {result.get('exposure', float('nan')):.6g} s ({src}), {chs}"
    )


def _draw_spectrum(
    panels: list[Panel],
    path: str | Path,
    *,
    truth_lines: Lines | None = None,
    title: str = "Flux spectrum",
) -> None:
    panels = _fold_narrow(panels)
    plt = _plt()
    fig, axes = plt.subplots(len(panels), 1, figsize=(11, 3.2 * len(panels)), squeeze=False)
    _spectrum_axes(axes[:, 0], panels, truth_lines)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.35 / (3.2 * len(panels))))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _spectrum_axes(
    axes: Iterable[Axes], panels: list[Panel], truth_lines: Lines | None = None
) -> None:
    for ax, pn in zip(axes, panels):
        lo, hi = pn["lo"], pn["hi"]
        floor = 1e-2
        if pn["env_freq"] is not None:
            ax.semilogy(
                pn["env_freq"],
                np.maximum(pn["env_amp"], 1e-3),
                lw=0.6,
                color="0.45",
                label="|2p_f| (max-pooled)",
            )
        if pn["threshold"]:
            alpha = f" (α={pn['alpha']:.2g})" if pn.get("alpha") else ""
            ax.axhline(
                pn["threshold"], color="tab:red", lw=1, ls="--", label=f"CFAR threshold{alpha}"
            )
            floor = max(floor, pn["threshold"] / 30)
        if pn.get("thresholds"):
            lo_hi_thr = np.array(pn["thresholds"], dtype=np.float64)
            xs = np.column_stack(
                [lo_hi_thr[:, 0], lo_hi_thr[:, 1], np.full(len(lo_hi_thr), np.nan)]
            )
            ys = np.column_stack(
                [lo_hi_thr[:, 2], lo_hi_thr[:, 2], np.full(len(lo_hi_thr), np.nan)]
            )
            ax.plot(xs.ravel(), ys.ravel(), color="tab:red", lw=1.5, label="CFAR thresholds")
            floor = max(floor, float(lo_hi_thr[:, 2].min()) / 30)
        if pn.get("noise"):
            ax.axhline(2 * pn["noise"], color="tab:red", lw=1, ls=":", label="noise level 2√N/W")
            floor = max(floor, pn["noise"] / 30)
        if pn["comps"]:
            f, a = zip(*pn["comps"])
            if pn["env_freq"] is None:
                ax.vlines(f, floor, a, color="tab:blue", lw=0.8)
            ax.semilogy(f, a, "o", ms=3, color="tab:blue", label=f"components ({len(pn['comps'])})")
        if truth_lines is not None:
            tl = [(f, a) for f, a, _ in truth_lines if lo <= f <= hi]
            if tl:
                f, a = zip(*tl)
                ax.semilogy(f, a, "o", mfc="none", ms=6, color="tab:green", mew=0.8, label="truth")
        log_x = pn.get("log_x", lo > 0 and hi / lo > 1e3)
        if log_x:
            ax.set_xscale("log")
        if pn["env_freq"] is not None and hi > lo:
            ax.set_xlim(lo, hi)
        elif log_x:
            ax.set_xlim(lo / 1.5, hi * 1.5)
        elif hi > lo:
            ax.set_xlim(lo - 0.03 * (hi - lo), hi + 0.03 * (hi - lo))
        ax.set_yscale("log")
        ax.set_ylim(bottom=floor)
        ax.set_xlabel("frequency (Hz)")
        ax.set_ylabel("amplitude (photons/s)")
        ax.set_title(pn["title"], fontsize=9)
        ax.legend(fontsize=7, loc="upper right")


def plot_timescales(
    flux: FluxFunction,
    path: str | Path,
    *,
    windows: Sequence[float],
    center_s: float,
    cutoffs_hz: Sequence[float],
    exposure_s: float,
    truth: Truth | None = None,
    n: int = 10_000,
    title: str = "Reconstructed flux",
    sharp: bool = False,
) -> list[dict[str, Any]]:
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
    stats = _draw_timescales(
        axes[:, 0],
        flux,
        windows,
        cutoffs_hz,
        center_s=center_s,
        exposure_s=exposure_s,
        truth=truth,
        n=n,
        sharp=sharp,
    )
    fig.suptitle(title + ("\nsharp: may ring below zero" if sharp else f"\n{flux.label}"))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return stats


def _draw_timescales(
    axes: Iterable[Axes],
    flux: FluxFunction,
    windows: Sequence[float],
    cutoffs_hz: Sequence[float],
    *,
    center_s: float,
    exposure_s: float,
    truth: Truth | None,
    n: int,
    sharp: bool = False,
) -> list[dict[str, Any]]:
    """Each panel: the shown flux (non-negative kernels, smoothed at the panel's cutoff by
    ``f_c·sinc²``), its ±2 sd noise band, and 0; ``sharp``: the plain sum low-passed at the
    cutoff, labelled so.  Returns per panel ``{"window", "start", "cutoff_hz",
    "min_over_dc", "noise_sd_over_dc", "below_noise"}``."""
    stats = []
    for ax, w, fc in zip(axes, windows, cutoffs_hz):
        start = 0.0 if w >= exposure_s else center_s - w / 2
        # the mean over each of n equal intervals (one NUFFT over the terms,
        # FluxFunction.grid_means: a box of the plot's resolution, itself a non-negative
        # kernel), drawn at the intervals' centres
        off = (np.arange(n) + 0.5) * (w / n)
        lp = flux.lowpass(fc) if sharp else flux.smooth(fc)
        y = lp.grid_means(repr(float(start)), float(w / n), n, sharp=sharp)
        sd = lp.noise_sd(off, sharp=sharp, values=y)
        unit, scale = _time_unit(w)
        what = "sharp: may ring below zero" if sharp else lp.label
        ax.fill_between(
            off * scale,
            y - 2 * sd,
            y + 2 * sd,
            color="tab:blue",
            alpha=0.2,
            lw=0,
            label="±2 sd noise",
        )
        ax.plot(
            off * scale,
            y,
            lw=0.8,
            color="tab:red" if sharp else "tab:blue",
            label=f"probing (≤ {fc:.3g} Hz{', brick wall' if sharp else ', sinc² smoothed'}; "
            f"{what})",
        )
        ax.axhline(0.0, color="0.6", lw=0.5)
        dc = flux.dc if flux.dc > 0 else 1.0
        wv = lp.white_variance(sharp=sharp)
        stats.append(
            {
                "window": float(w),
                "start": float(start),
                "cutoff_hz": float(fc),
                "min_over_dc": float(y.min() / dc),
                "noise_sd_over_dc": float(np.sqrt(wv) / dc) if wv else 0.0,
                "below_noise": bool(np.any(y < -4.0 * sd)),
            }
        )
        if truth is not None:
            yt = truth(start + off, fc)
            ax.plot(off * scale, yt, lw=0.8, ls="--", color="tab:orange", label="truth")
        ax.set_xlabel(f"time − {start:.9g} s ({unit})")
        ax.set_ylabel("photons/s")
        ax.set_title(
            f"window {w:g} s — min {y.min() / dc:+.3f}·dc, noise sd "
            f"{stats[-1]['noise_sd_over_dc']:.3f}·dc" + (" (SHARP)" if sharp else ""),
            fontsize=9,
        )
        ax.legend(fontsize=7, loc="upper right")
    return stats


def _time_unit(w: float) -> tuple[str, float]:
    for unit, scale in (("s", 1.0), ("ms", 1e3), ("µs", 1e6), ("ns", 1e9), ("ps", 1e12)):
        if w * scale >= 1.0:
            last = (unit, scale)
            if w * scale < 1000:
                return unit, scale
    return last


def timescale_windows(result: dict[str, Any], n: int = 4) -> tuple[list[float], list[float]]:
    """Four timescales for a result's flux: the exposure down to four periods of its
    fastest component, spaced geometrically, each smoothed at 5000/window (the demo's
    choice: about the plot's own resolution of 10 000 points);
    :func:`probing.display.timescale_windows`.

    Returns
    -------
    windows, cutoffs_hz : list of float
    """
    freqs = [c["frequency"] for c in result.get("components", [])]
    return tw(float(result["exposure"]), freqs, n)


def plot_result(
    result: dict[str, Any], path: str | Path, *, title: str | None = None, sharp: bool = False
) -> list[dict[str, Any]]:
    """A saved RESULT.json as one figure: its spectrum (:func:`result_panels`) above its
    flux at four timescales (:func:`timescale_windows`, drawn as :func:`plot_timescales`):
    the shown flux with its noise band, or with ``sharp`` the plain sum, labelled so.
    Returns the panels' statistics (see :func:`_draw_timescales`)."""
    panels = _fold_narrow(result_panels(result))
    windows, cutoffs = timescale_windows(result)
    plt = _plt()
    heights = [3.2] * len(panels) + [2.6] * len(windows)
    fig, axes = plt.subplots(
        len(heights),
        1,
        figsize=(11, sum(heights)),
        squeeze=False,
        gridspec_kw={"height_ratios": heights},
    )
    _spectrum_axes(axes[: len(panels), 0], panels)
    try:
        flux = FluxFunction.from_result(result)
    except (KeyError, TypeError, ValueError) as exc:
        plt.close(fig)
        raise InputError(f"result lacks {exc} (not a fluxprobe probe RESULT.json?)") from None
    w = float(result["exposure"])
    stats = _draw_timescales(
        axes[len(panels) :, 0],
        flux,
        windows,
        cutoffs,
        center_s=w / 2,
        exposure_s=w,
        truth=None,
        n=10_000,
        sharp=sharp,
    )
    what = "sharp: may ring below zero" if sharp else flux.label
    fig.suptitle((title or _result_title(result)) + f"\n{what}", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.6 / sum(heights)))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return stats
