"""``fluxprobe experiment NAME``: the seed's simulations (G.1–G.4) and E.2.3, tables and plots.

Runs one of ``pulse-train`` (G.1, Figure 4), ``dead-time`` (G.2, Figure 24), ``normality``
(G.4, Figure 29), ``nlos`` (G.3, Figure 25) or ``e23`` (E.2.3, Figure 9: a pulse train
probed from 2657 timestamps against a synchronised TCSPC histogram, on the simulated lab)
and writes ``NAME.json`` (configuration, summary, table) and ``NAME_*.png`` into the output
folder; ``e23`` also prints its numbers against the histogram's.  ``--quick`` is the test-suite
size; ``--mode medium`` what fits minutes on a laptop; the default is the seed's full size.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

from fluxprobe.errors import InputError

from ._common import write_json

if TYPE_CHECKING:
    import numpy as np
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from fluxprobe.research.experiments import ExperimentResult

NAMES = ("pulse-train", "dead-time", "normality", "nlos", "e23")


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "experiment",
        help="run one of the seed's simulations (pulse-train, dead-time, normality, nlos) "
        "or E.2.3 (e23: probing against a TCSPC histogram)",
        description=__doc__.split("\n\n")[1],
    )
    p.add_argument("name", choices=NAMES, help="experiment")
    p.add_argument("--quick", action="store_true", help="small run (same as --mode quick)")
    p.add_argument(
        "--mode",
        choices=("quick", "medium", "full"),
        default=None,
        help="size of the run (default full)",
    )
    p.add_argument(
        "--output",
        "-o",
        default="experiment-out",
        metavar="DIR",
        help="output folder (default experiment-out)",
    )
    p.add_argument("--no-plots", action="store_true", help="write the JSON table only")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from fluxprobe.research.experiments import get_experiment  # deferred: fast CLI startup

    mode = args.mode or ("quick" if args.quick else "full")
    if args.quick and args.mode not in (None, "quick"):
        raise InputError("--quick and --mode are exclusive")
    mod = get_experiment(args.name)
    cfg = getattr(mod.Config, mode)()
    result = mod.run(cfg)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    stem = args.name.replace("-", "_")
    write_json(out / f"{stem}.json", result.to_dict())
    written = [f"{stem}.json"]
    if not args.no_plots:
        written += PLOTTERS[args.name](result, out, stem)
    for line in REPORTERS.get(args.name, lambda r: [])(result):
        print(line)
    print(
        f"{args.name} ({mode}): {len(result.table)} rows in {result.runtime_s:.1f} s -> "
        f"{out}/ [{', '.join(written)}]"
    )
    return 0


# ----------------------------------------------------------------------------- numbers
def report_e23(result: ExperimentResult) -> list[str]:
    """E.2.3's numbers: each method's photons, FWHM, peak and RMSE against the truth, and
    the seed's own figures beside them."""
    s = result.summary
    p, seed = s["probing"], s["seed_reported"]

    def ps(x: float | None) -> str:
        return "   -   " if x is None else f"{x * 1e12:7.1f}"

    lines = [
        f"probing: first {p['n_timestamps']} timestamps ({p['exposure_s'] * 1e3:.2f} ms), "
        f"0-{p['fmax_hz'] / 1e9:g} GHz in {p['step_hz']:.4g} Hz steps: {p['n_frequencies']:.3g} "
        f"frequencies, alpha {p['alpha']:.2g}, {p['n_components']} components, "
        f"{p['runtime_s']:.1f} s",
        f"TCSPC histogram: {s['histogram']['n_photons']:,} photons in "
        f"{s['histogram']['exposure_s']:g} s, {s['histogram']['bin_s'] * 1e12:g} ps bins, "
        f"against the laser sync ({s['histogram']['n_sync']} edges, divided)",
        "method      photons   FWHM ps   peak ns   RMSE vs truth (cps)   seed: FWHM ps, peak ns",
    ]
    for r in result.table:
        ref = seed.get(r["method"])
        theirs = f"{ref['fwhm_s'] * 1e12:5.0f}  {ref['peak_s'] * 1e9:.3f}" if ref else ""
        n = f"{r['n_photons']:>9,}" if r["n_photons"] is not None else "        -"
        lines.append(
            f"{r['method']:<10}{n}   {ps(r['fwhm_s'])}   {r['peak_s'] * 1e9:7.4f}   "
            f"{r['rmse_cps']:19.4g}   {theirs}"
        )
    lines.append(
        f"shift probing - histogram: {s['shift_probing_minus_histogram_s'] * 1e12:+.1f} ps "
        f"(seed: +8 ps); {s['photon_ratio']:.0f}x fewer photons for probing (seed: 100x)"
    )
    return lines


REPORTERS = {"e23": report_e23}


# ----------------------------------------------------------------------------- plots
def _plt() -> ModuleType:
    import matplotlib  # deferred: fast CLI startup, heavy (matplotlib), plots only

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # deferred: fast CLI startup, heavy (matplotlib), plots only

    return plt


def _save(fig: Figure, path: Path) -> str:
    fig.savefig(path, dpi=110)
    _plt().close(fig)
    return path.name


def plot_pulse_train(result: ExperimentResult, out: Path, stem: str) -> list[str]:
    import numpy as np  # deferred: fast CLI startup, heavy (numpy)

    plt = _plt()
    trains = result.summary["trains"]
    files = []
    fig, axes = plt.subplots(1, len(trains), figsize=(5.5 * len(trains), 4.2), squeeze=False)
    for ax, tr in zip(axes[0], trains):
        pe = tr["per_exposure"]
        n = [e["mean_n"] for e in pe]
        for key, style, label in (
            ("rmse_histogram", "s-", "histogramming (4 ps bins)"),
            ("rmse_probing", "o-", "flux probing"),
            ("rmse_oracle", "^-", "oracle probing"),
        ):
            ax.loglog(n, [e[key] for e in pe], style, ms=4, label=label)
        ax.axvline(100, color="0.7", lw=0.8, ls=":")
        ax.set_xlabel("timestamps in the stream")
        ax.set_ylabel("RMSE at bin centres (photons/s)")
        ax.set_title(
            f"{tr['fwhm_s'] * 1e12:.0f} ps pulses, probing to {tr['fmax_hz'] / 1e9:g} GHz"
            f" ({tr['n_streams']} stream{'s' * (tr['n_streams'] > 1)}/point)",
            fontsize=9,
        )
        ax.legend(fontsize=8)
    fig.tight_layout()
    files.append(_save(fig, out / f"{stem}_rmse.png"))
    arr = result.arrays
    ti = [i for i in range(len(trains)) if f"train{i}_t" in arr]
    if ti:
        fig, axes = plt.subplots(1, len(ti), figsize=(5.5 * len(ti), 4.0), squeeze=False)
        for ax, i in zip(axes[0], ti):
            t = arr[f"train{i}_t"]
            c = 25e-9
            w = 6 * trains[i]["fwhm_s"] + 40e-12
            sel = np.abs(t - c) < w
            x = (t[sel] - c) * 1e12
            ax.step(
                x,
                arr[f"train{i}_histogram"][sel],
                where="mid",
                color="0.6",
                lw=0.7,
                label="histogram",
            )
            ax.plot(x, arr[f"train{i}_truth"][sel], "k", lw=1.6, label="truth")
            ax.plot(x, arr[f"train{i}_probing"][sel], "tab:blue", lw=1, label="probing")
            ax.plot(x, arr[f"train{i}_oracle"][sel], "tab:green", lw=1, ls="--", label="oracle")
            ax.set_xlabel("time from the pulse centre (ps)")
            ax.set_ylabel("flux (photons/s)")
            ax.set_title(f"{trains[i]['fwhm_s'] * 1e12:.0f} ps, longest exposure", fontsize=9)
            ax.legend(fontsize=8)
        fig.tight_layout()
        files.append(_save(fig, out / f"{stem}_pulses.png"))
    return files


def plot_dead_time(result: ExperimentResult, out: Path, stem: str) -> list[str]:
    plt = _plt()
    cfg = result.config
    rates, tones = cfg["rates_cps"], cfg["n_tones"]
    arr = result.arrays
    t = arr["t"] * 1e3
    fig, axes = plt.subplots(
        len(tones),
        len(rates),
        figsize=(3.2 * len(rates), 2.3 * len(tones)),
        squeeze=False,
        sharex=True,
    )
    loss = {(r["rate_cps"], r["n_tones"]): r["loss_fraction"] for r in result.table}
    for ni, n in enumerate(tones):
        for ri, rate in enumerate(rates):
            ax = axes[ni, ri]
            key = f"r{ri}_n{ni}"
            ax.plot(t, arr[key + "_truth"] / rate, "k", lw=1.2, label="incident flux")
            ax.plot(
                t,
                arr[key + "_compensated"] / rate,
                "tab:blue",
                lw=0.9,
                label="compensated (Alg. 1)",
            )
            ax.plot(t, arr[key + "_uncompensated"] / rate, "tab:red", lw=0.9, label="uncompensated")
            ax.set_title(
                f"{rate:.0e} pps, {n} tone{'s' * (n > 1)}, {100 * loss[(rate, n)]:.0f}% lost",
                fontsize=8,
            )
            if ri == 0:
                ax.set_ylabel("flux / dc")
            if ni == len(tones) - 1:
                ax.set_xlabel("time (ms)")
            ax.tick_params(labelsize=7)
    axes[0, 0].legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    files = [_save(fig, out / f"{stem}_flux.png")]
    cells = result.summary["cells"]
    fig, ax = plt.subplots(figsize=(6, 4))
    for n in tones:
        cs = [c for c in cells if c["n_tones"] == n]
        x = [c["rate_cps"] for c in cs]
        ax.semilogx(
            x,
            [c["amp_ratio_compensated_mean"] for c in cs],
            "o-",
            ms=4,
            label=f"compensated, {n} tones",
        )
        ax.semilogx(
            x,
            [c["amp_ratio_uncompensated_mean"] for c in cs],
            "x:",
            ms=4,
            label=f"uncompensated, {n} tones",
        )
    ax.axhline(1.0, color="0.5", lw=0.8)
    ax.set_xlabel("incident flux (photons/s)")
    ax.set_ylabel("estimated / true amplitude")
    ax.set_title("amplitude ratio over the true tones (0 = not detected)", fontsize=9)
    ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    files.append(_save(fig, out / f"{stem}_amplitudes.png"))
    return files


def _ellipse(ax: Axes, mu: complex, c: np.ndarray, k: float, **kw: Any) -> None:
    import numpy as np  # deferred: fast CLI startup, heavy (numpy)

    lam, vec = np.linalg.eigh(c)
    th = np.linspace(0, 2 * math.pi, 200)
    pts = vec @ (np.sqrt(np.maximum(lam, 0))[:, None] * np.stack([np.cos(th), np.sin(th)]))
    ax.plot(mu.real + k * pts[0], mu.imag + k * pts[1], **kw)


def plot_normality(result: ExperimentResult, out: Path, stem: str) -> list[str]:
    import numpy as np  # deferred: fast CLI startup, heavy (numpy)

    plt = _plt()
    cfg = result.config
    ns, fs = cfg["n_values"], cfg["probe_hz"]
    arr = result.arrays
    rows = {(r["n_mean"], r["frequency_hz"]): r for r in result.table}
    fig, axes = plt.subplots(
        len(ns), 2 * len(fs), figsize=(2.6 * 2 * len(fs), 2.4 * len(ns)), squeeze=False
    )
    for i, n in enumerate(ns):
        p, mu, cv = arr[f"p_{n}"], arr[f"mu_{n}"], arr[f"cov_{n}"]
        for j, f in enumerate(fs):
            c = np.array([[cv[j, 0], cv[j, 1]], [cv[j, 1], cv[j, 2]]])
            ax = axes[i, 2 * j]
            ax.plot(p[:3000, j].real, p[:3000, j].imag, ".", ms=1.5, alpha=0.4, color="tab:blue")
            for k in (1, 2, 3):
                _ellipse(ax, mu[j], c, k, color="k", lw=0.7)
            ax.set_title(f"n={n}, f={f:g} Hz: joint", fontsize=7)
            ax.tick_params(labelsize=6)
            ax = axes[i, 2 * j + 1]
            x = p[:, j].real
            sd = math.sqrt(c[0, 0])
            ax.hist(x, bins=60, density=True, color="tab:blue", alpha=0.6)
            xx = np.linspace(mu[j].real - 4 * sd, mu[j].real + 4 * sd, 300)
            ax.plot(
                xx,
                np.exp(-0.5 * ((xx - mu[j].real) / sd) ** 2) / (sd * math.sqrt(2 * math.pi)),
                "k",
                lw=1,
            )
            r = rows[(n, f)]
            ax.set_title(f"Re p_f: KS {r['ks_re']:.3f} (joint {r['ks_joint']:.3f})", fontsize=7)
            ax.tick_params(labelsize=6)
    fig.tight_layout()
    return [_save(fig, out / f"{stem}_distributions.png")]


def plot_nlos(result: ExperimentResult, out: Path, stem: str) -> list[str]:
    plt = _plt()
    rows = result.table
    x = [r["seed_equivalent_photons"] for r in rows]
    fig, ax = plt.subplots(figsize=(6, 4))
    for m, style in (("oracle", "^-"), ("probing", "o-"), ("binning", "s-")):
        ax.semilogx(x, [r[f"psnr_{m}"] for r in rows], style, ms=4, label=m)
    ax.set_xlabel("photons (seed-equivalent: photons per slot × 27.648 M)")
    ax.set_ylabel("PSNR (dB)")
    v = result.summary["video"]
    ax.set_title(f"NLOS video {v[2]}×{v[1]} px × {v[0]} frames, 36.17 ns slots", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    files = [_save(fig, out / f"{stem}_psnr.png")]
    arr = result.arrays
    levels = list(range(len(rows)))
    frame = 0
    fig, axes = plt.subplots(4, len(levels), figsize=(2.4 * len(levels), 7.2), squeeze=False)
    for c, li in enumerate(levels):
        for r, name in enumerate(("truth", "probing", "oracle", "binning")):
            img = arr["truth"] if name == "truth" else arr[f"level{li}_{name}"]
            ax = axes[r, c]
            ax.imshow(img[frame], cmap="gray", vmin=0, vmax=255, interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(f"{x[li]:.3g} photons", fontsize=8)
            if c == 0:
                ax.set_ylabel(name, fontsize=8)
    fig.tight_layout()
    files.append(_save(fig, out / f"{stem}_frames.png"))
    return files


def plot_e23(result: ExperimentResult, out: Path, stem: str) -> list[str]:
    """Figure 9 of the seed: the reconstructed train over four periods of absolute time,
    one pulse with the TCSPC histogram and the truth, and a zoom on its peak."""
    import numpy as np  # deferred: fast CLI startup, heavy (numpy)

    plt = _plt()
    a = result.arrays
    s = result.summary
    by = {r["method"]: r for r in result.table}
    fig = plt.figure(figsize=(11, 7.5))
    top = fig.add_subplot(2, 1, 1)
    top.plot(a["train_t"] * 1e9, a["train_probing"] / 1e6, "tab:blue", lw=0.9)
    top.set_xlabel("absolute time t (ns from the stream's first tick)")
    top.set_ylabel("flux (Mcps)")
    top.set_title(
        f"reconstructed pulse train: first {s['probing']['n_timestamps']} timestamps, "
        f"probed to {s['probing']['fmax_hz'] / 1e9:g} GHz ({s['probing']['n_components']} "
        "components)",
        fontsize=9,
    )
    peak = by["truth"]["peak_s"]
    for i, half in enumerate((0.5e-9, 0.12e-9)):
        ax = fig.add_subplot(2, 2, 3 + i)
        sel = np.abs(a["hist_t"] - peak) < half
        ax.step(
            (a["hist_t"][sel] - peak) * 1e12 + 0.0,
            a["hist_rates"][sel] / 1e6,
            where="mid",
            color="0.55",
            lw=0.8,
            label=f"TCSPC histogram ({by['histogram']['n_photons']:,} photons)",
        )
        sel = np.abs(a["pulse_t"] - peak) < half
        x = (a["pulse_t"][sel] - peak) * 1e12
        ax.plot(x, a["pulse_truth"][sel] / 1e6, "k", lw=1.4, label="truth (simulator)")
        ax.plot(
            x,
            a["pulse_probing"][sel] / 1e6,
            "tab:blue",
            lw=1.1,
            label=f"probing, sharp ({by['probing']['n_photons']:,} photons)",
        )
        ax.set_xlabel(f"time from the true peak at {peak * 1e9:.3f} ns after the sync (ps)")
        ax.set_ylabel("flux (Mcps)")
        fw = {k: by[k]["fwhm_s"] for k in ("probing", "histogram", "truth")}
        ax.set_title(
            "FWHM " + ", ".join(f"{k} {v * 1e12:.0f} ps" for k, v in fw.items() if v is not None),
            fontsize=8,
        )
        if i == 0:
            ax.legend(fontsize=7)
    fig.tight_layout()
    return [_save(fig, out / f"{stem}_pulses.png")]


PLOTTERS = {
    "e23": plot_e23,
    "pulse-train": plot_pulse_train,
    "dead-time": plot_dead_time,
    "normality": plot_normality,
    "nlos": plot_nlos,
}
