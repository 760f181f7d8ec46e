"""``fluxprobe bench``: error against run time of every engine and setting.

Writes ``bench.json`` (all rows), ``bench.md`` (a markdown table) and ``bench.png`` (error
vs run time per problem size, Pareto front marked) to ``--output``.  ``--quick`` finishes
within about a minute (CI runs it); the default sweeps M ∈ {10³ … 10⁶} and N ∈ {10⁶ … 10⁹}
within a time budget; ``--target e21`` times the seed's 1.67·10⁹-frequency band (E.2.1).

``--reconstruction`` measures what a user trades for time instead: the flux RMSE against
the simulator's truth, missed and spurious lines, amplitude/phase and pulse errors, as the
plan's knobs change (``research.bench_reconstruction``); it writes ``reconstruction.json``,
``reconstruction.md`` and one ``reconstruction-SCENE.png`` per scene.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fluxprobe.errors import InputError

from ._common import HelpText, help_fields

if TYPE_CHECKING:
    from matplotlib.axes import Axes

#: one measured row of a benchmark (JSON-able; its keys by kind of row)
Row = dict[str, Any]


def _scene_names() -> str:
    """The benchmark's scenes, as :func:`research.bench_truth.cases` names them."""
    from fluxprobe.research.bench_truth import cases  # deferred: fast CLI startup

    return ", ".join(c.name for c in cases(quick=True))


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "bench",
        help="measure engines: error against run time",
        description=__doc__.split("\n\n")[0],
    )
    p.add_argument("--output", "-o", default="bench-out")
    p.add_argument("--quick", action="store_true", help="small sizes, < 1 minute")
    p.add_argument(
        "--reconstruction",
        action="store_true",
        help="reconstruction error (flux RMSE, lines missed/spurious, pulse width) against "
        "run time on simulated scenes with known truth, as the plan's knobs change",
    )
    scene = p.add_argument(
        "--scene",
        action="append",
        default=None,
        metavar="NAME",
        help="--reconstruction: only this scene (repeatable): %(scene_names)s",
    )
    help_fields(scene, scene_names=HelpText(_scene_names))  # only when the help is shown
    p.add_argument(
        "--target",
        choices=["e21", "e22", "all"],
        default=None,
        help="time a seed target instead of the sweep (e21: 1.67e9 freqs, 7.7k ts; "
        "e22: the room-scale 5.7e10 freqs x 940k ts, exhaustive and adaptive; all: every "
        "target, each in its own process, in one table beside the plain finufft scan of "
        "the same run, with peak RSS and the machine)",
    )
    p.add_argument(
        "--fraction",
        type=float,
        default=1.0,
        help="e21/e22: time this fraction of the exhaustive band and extrapolate (the "
        "plain finufft scan, the double scan and the float32 tier side by side)",
    )
    p.add_argument(
        "--e22-fraction",
        type=float,
        default=0.002368,
        help="all: the fraction of the E.2.2 band timed (default 0.002368: 16 sub-bands of "
        "2^23 in 2 chunks of 8; 0.000592: 4 in chunks of 2, quicker but per-chunk costs "
        "weigh 4x more); --fraction is E.2.1's there (default 0.02)",
    )
    p.add_argument(
        "--skip-adaptive",
        action="store_true",
        help="e22: time only the exhaustive plan",
    )
    p.add_argument(
        "--exhaustive-result",
        default=None,
        metavar="RESULT.json",
        help="e22: reuse an exhaustive RESULT.json (fluxprobe probe --band 0:100:0.5 "
        "--band 100:17e9) instead of scanning; its strong lines are the "
        "reference of the adaptive plan's recall",
    )
    p.add_argument("--repeats", type=int, default=None, help="repeats per setting (median)")
    p.add_argument(
        "--sizes",
        default=None,
        metavar="MxN[,MxN...]",
        help="sweep only these problem sizes (timestamps x frequencies), "
        "e.g. 1e3x1e6,1e6x1e8; default M in 1e3..1e6, N in 1e6..1e9",
    )
    p.add_argument(
        "--budget",
        type=float,
        default=1800.0,
        help="skip sizes whose estimate exceeds this many seconds per setting",
    )
    p.set_defaults(func=run)


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    import platform  # deferred: fast CLI startup (platform)

    return platform.processor() or platform.machine()


def _machine() -> dict:
    import platform  # deferred: fast CLI startup (platform)
    import subprocess  # deferred: fast CLI startup (subprocess)

    try:
        import finufft  # deferred: heavy (finufft, a native library)

        finufft_version = finufft.__version__
    except Exception:
        finufft_version = "not installed"

    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=5
        ).stdout.strip()
    except Exception:
        commit = "unknown"
    return {
        "machine": platform.machine(),
        "processor": platform.processor() or "",
        "cpu": _cpu_model(),
        "cores": os.cpu_count(),
        "load_average": [round(x, 2) for x in os.getloadavg()],
        "finufft": finufft_version,
        "python": platform.python_version(),
        "commit": commit,
    }


def run(args: argparse.Namespace) -> int:
    import numpy as np  # deferred: fast CLI startup, heavy (numpy)

    from fluxprobe.probing.nufft import NufftSettings  # deferred: fast CLI startup
    from fluxprobe.probing.opencl import available  # deferred: fast CLI startup
    from fluxprobe.research import bench  # deferred: fast CLI startup

    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    info = _machine()
    rows = []
    t_start = time.perf_counter()
    if args.reconstruction:
        if args.target:
            raise InputError("--reconstruction and --target are exclusive")
        return _reconstruction(args, out, info, t_start)
    if args.target == "all":
        from ._bench_targets import run_all  # deferred: fast CLI startup

        if not 0 < args.e22_fraction < 1:
            raise InputError(f"--e22-fraction must be in (0, 1), got {args.e22_fraction!r}")
        return run_all(args, out, info)
    opencl_ok = bool(available())
    if args.target == "e22":
        if not 0 < args.fraction <= 1:
            raise InputError(f"--fraction must be in (0, 1], got {args.fraction!r}")
        reference = None
        if args.exhaustive_result:
            p = Path(args.exhaustive_result)
            try:
                reference = json.loads(p.read_text())
            except (OSError, ValueError) as e:
                raise InputError(f"--exhaustive-result {p}: not a RESULT.json ({e})") from None
            if not isinstance(reference, dict) or not {"components", "bands"} <= reference.keys():
                raise InputError(
                    f"--exhaustive-result {p}: not a RESULT.json (no components and bands)"
                )
        s = bench.e22_stream()
        print(f"E.2.2 scene: {s.n} timestamps over {s.exposure_s:g} s")
        if args.fraction < 1:  # the exhaustive slice, also beside a given reference
            for r in bench.e22_exhaustive_tiers(
                s, fraction=args.fraction, repeats=args.repeats or 1
            ):
                rows.append(r)
                print(_tier_line(r))
        elif reference is None:
            r, reference = bench.e22_exhaustive(s, fraction=args.fraction)
            rows.append(r)
            (out / "e22-exhaustive.json").write_text(json.dumps(reference or {}) + "\n")
            print(
                f"E.2.2 exhaustive: {r['N']:.3g} frequencies: {r['seconds']:.0f} s"
                f"{' (extrapolated from a slice)' if r['extrapolated'] else ''}, "
                f"{r['n_components']} components"
            )
        for _ in range(0 if args.skip_adaptive else args.repeats or 1):
            r = bench.e22_adaptive(s, reference=reference)
            rows.append(r)
            rec = (
                f", recall {r['found']}/{r['strong_reference']} of the exhaustive scan's "
                f"strong lines"
                if "recall" in r
                else ""
            )
            print(
                f"E.2.2 adaptive: {r['seconds']:.1f} s, {r['N']:.3g} frequencies probed, "
                f"{r['n_components']} components{rec}"
            )
    elif args.target == "e21":
        import dataclasses  # deferred: fast CLI startup (dataclasses)

        if not 0 < args.fraction <= 1:
            raise InputError(f"--fraction must be in (0, 1], got {args.fraction!r}")
        s, band = bench.make_case(7700, 1_666_166_667, window_s=0.1, fmin=3e6)
        full = band.count
        if args.fraction < 1:  # the band's first frequencies, same α, sub-bands and FFTW
            band = dataclasses.replace(band, count=max(2, int(full * args.fraction)))
        # the plain finufft scan, the double scan and the float32 tier, interleaved
        fftw32 = "measure" if full >= 2e8 else "auto"
        for r in bench.tiers_against_plain(
            band,
            repeats=args.repeats or 3,
            case="E.2.1 high band",
            fftw32=fftw32,
            plain_sigma=1.25,
        ):
            if band.count < full:
                r.update(
                    N=full,
                    seconds=r["seconds"] * full / band.count,
                    cpu_seconds=r["cpu_seconds"] * full / band.count,
                    slice_seconds=r["seconds"],
                    slice_frequencies=band.count,
                    fraction=args.fraction,
                    extrapolated=True,
                )
            rows.append(r)
            print(_tier_line(r))
        err_max, _ = bench._accuracy(
            band, NufftSettings(precision="float64"), np.random.default_rng(0)
        )
        dbl = next(r for r in rows if r["engine"] == "nufft" and r["precision"] == "float64")
        dbl["err_max"] = err_max  # the double scan, sampled chunks vs exact sums
        print(f"E.2.1 double scan: err_max {err_max:.2g} of the noise level")
    else:
        if args.sizes:
            sizes = _parse_sizes(args.sizes)
        elif args.quick:
            sizes = [(1000, 500_000), (10_000, 500_000)]
        else:
            sizes = [
                (m, n)
                for m in (1000, 10_000, 100_000, 1_000_000)
                for n in (1_000_000, 10_000_000, 100_000_000, 1_000_000_000)
            ]
        rng = np.random.default_rng(0)
        grid = bench.engine_grid(args.quick, opencl_ok)
        # warm-up, not timed: imports, finufft/FFTW plans and OpenCL builds would otherwise
        # be charged to the first setting of the first size
        # (on the first size, so that FFTW plans the sub-band sizes that are timed)
        ws, wband = bench.make_case(*sizes[0])
        for settings, workers, _ in grid:
            bench.run_case(ws, wband, settings, workers=workers, max_direct_work=2e6)
        direct_work = 2e7 if args.quick else 3e8
        for m, n in sizes:
            s, band = bench.make_case(m, n)
            rows.append({**bench.peer_numpy_exact(s, band), "case": f"M={m} N={n}"})
            rows.append({**bench.peer_numpy_float_seconds(s, band, rng), "case": f"M={m} N={n}"})
            peer = bench.peer_astropy(s, band, rng)
            if peer:
                rows.append({**peer, "case": f"M={m} N={n}"})
            for settings, workers, kind in grid:
                est = n * (20e-9 + m * 16 * 2e-9 / settings.block_size(n, m)) / workers
                if est > args.budget:
                    rows.append(
                        {
                            **settings.describe(),
                            "M": m,
                            "N": n,
                            "skipped": f"estimated {est:.0f} s > budget",
                            "case": f"M={m} N={n}",
                        }
                    )
                    continue
                r = bench.run_case(
                    s,
                    band,
                    settings,
                    workers=workers,
                    executor=kind,
                    repeats=args.repeats or (1 if args.quick else 3),
                    max_direct_work=direct_work,
                )
                r["case"] = f"M={m} N={n}"
                rows.append(r)
            _write(out, info, rows, t_start, final=False)  # a stopped sweep keeps its rows
    report = _write(out, info, rows, t_start)
    print(
        f"{len(rows)} rows in {report['total_seconds']:.0f} s -> {out}/bench.md, "
        f"{out}/bench.json, {out}/bench.png"
    )
    return 0


def _tier_line(r: dict) -> str:
    same = ""
    if "same_detections" in r:
        same = f", detections {'==' if r['same_detections'] else '!='} the double scan's"
    extra = " (extrapolated from a slice)" if r.get("extrapolated") else ""
    return (
        f"{r['case']}: {r['engine']} {r['precision']}"
        f"{' sigma=' + str(r['upsampfac']) if 'upsampfac' in r else ''}: "
        f"{r['N']:.3g} frequencies x {r['M']} "
        f"timestamps: {r['seconds']:.1f} s{extra} median of {r.get('repeats', 1)}, "
        f"{r['vs_plain']:.2f}x the plain scan"
        + (f" (CPU time {r['cpu_vs_plain']:.2f}x)" if "cpu_vs_plain" in r else "")
        + same
    )


def _parse_sizes(text: str) -> list[tuple[int, int]]:
    sizes = []
    for part in text.split(","):
        try:
            m, n = (int(float(v)) for v in part.lower().split("x"))
        except ValueError:
            raise InputError(f"--sizes: {part!r} is not MxN (e.g. 1e4x1e7)") from None
        if m < 2 or n < 2:
            raise InputError(f"--sizes: {part!r}: M and N must be at least 2")
        sizes.append((m, n))
    return sizes


def _write(
    out: Path, info: dict[str, Any], rows: list[Row], t_start: float, final: bool = True
) -> dict[str, Any]:
    report = {
        "machine": {**info, "load_average_end": [round(x, 2) for x in os.getloadavg()]},
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "rows": rows,
        "total_seconds": time.perf_counter() - t_start,
        "complete": final,
    }
    (out / "bench.json").write_text(json.dumps(report, indent=1, default=str) + "\n")
    (out / "bench.md").write_text(_markdown(rows, info))
    if final:
        _plot(rows, out / "bench.png")
    return report


def _fmt(x: float | None, spec: str) -> str:
    return "—" if x is None else format(x, spec)


def _markdown(rows: list[Row], info: dict[str, Any]) -> str:
    lines = [
        f"Machine: {info['machine']} {info['processor']}, {info['cores']} cores, "
        f"Python {info['python']}, commit {info['commit']}. Errors in units of the noise "
        "level √M/W; seconds are medians.",
        "",
        "| case | engine | settings | workers | executor | seconds | ns/freq | err max "
        "| err median |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if "skipped" in r:
            continue
        settings = ", ".join(
            f"{k}={v}"
            for k, v in r.items()
            if k in ("eps", "sub_band", "upsampfac", "precision", "n_trans")
        )
        if r.get("vs_plain") is not None:
            settings += f"; {r['vs_plain']:.2f}× the plain scan of the same run"
            if "cpu_vs_plain" in r:
                settings += f" (CPU time {r['cpu_vs_plain']:.2f}×)"
        if "same_detections" in r:
            settings += f"; same detections: {r['same_detections']}"
        extra = " (extrapolated)" if r.get("extrapolated") else ""
        lines.append(
            f"| {r.get('case', '')} | {r['engine']} | {settings} | {r.get('workers', 1)} | "
            f"{r.get('executor', 'threads')} | "
            f"{r['seconds']:.3g}{extra} | {r['ns_per_frequency']:.3g} | "
            f"{_fmt(r.get('err_max'), '.2g')} | {_fmt(r.get('err_median'), '.2g')} |"
        )
    return "\n".join(lines) + "\n"


def _error_time(
    ax: Axes,
    rows: list[Row],
    y: str,
    color: str,
    label: str,
    marker_of: Callable[[Row], str],
    *,
    front_rows: list[Row] | None = None,
) -> None:
    """Scatter rows' (seconds, y) on log axes in one colour, markers by ``marker_of(row)``
    (open where extrapolated), and draw the Pareto front of ``front_rows`` (default all)."""
    from fluxprobe.research.bench import pareto  # deferred: fast CLI startup

    for r in rows:
        ax.loglog(
            r["seconds"],
            max(r[y], 1e-16),
            marker_of(r),
            color=color,
            ms=5,
            mfc="none" if r.get("extrapolated") else color,
        )
    front = pareto(rows if front_rows is None else front_rows, y=y)
    if front:
        ax.loglog(
            [r["seconds"] for r in front],
            [max(r[y], 1e-16) for r in front],
            "-",
            color=color,
            lw=1,
            label=label,
        )


def _plot(rows: list[Row], path: Path) -> None:
    import matplotlib  # deferred: fast CLI startup, heavy (matplotlib), plots only

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # deferred: fast CLI startup, heavy (matplotlib), plots only

    cases = sorted({r.get("case", "") for r in rows if "skipped" not in r})
    fig, ax = plt.subplots(figsize=(9, 6))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    markers = {"nufft": "o", "opencl": "s", "numpy-direct-exact": "^", "numpy-float64-seconds": "x"}
    for i, case in enumerate(cases):
        rr = [
            r
            for r in rows
            if r.get("case") == case and "skipped" not in r and r.get("err_max") is not None
        ]
        _error_time(
            ax,
            rr,
            "err_max",
            colors[i % len(colors)],
            f"{case} (Pareto front)",
            lambda r: markers.get(r["engine"], "d"),
        )
    ax.set_xlabel("wall time (s)")
    ax.set_ylabel("max |p − p_exact| / (√M/W)")
    ax.set_title(
        "error against run time (o nufft, s opencl, ^ numpy exact, x float seconds;"
        " open = extrapolated)",
        fontsize=9,
    )
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ----------------------------------------------------------------------------- reconstruction
def _reconstruction(
    args: argparse.Namespace, out: Path, info: dict[str, Any], t_start: float
) -> int:
    from fluxprobe.research import bench_reconstruction as br  # deferred: fast CLI startup

    names = [c.name for c in br.cases(args.quick)]
    for name in args.scene or []:
        if name not in names:
            raise InputError(f"--scene {name!r}: choose from {', '.join(names)}")
    warm = br.warm_up()
    rows: list[dict] = []

    def report(final: bool) -> dict:
        rep = {
            "machine": info,
            "quick": bool(args.quick),
            "warm_up_seconds": warm,
            "rows": rows,
            "total_seconds": time.perf_counter() - t_start,
            "complete": final,
        }
        (out / "reconstruction.json").write_text(json.dumps(rep, indent=1, default=str) + "\n")
        (out / "reconstruction.md").write_text(_recon_markdown(rows, info, args.quick))
        return rep

    def on_row(r: dict) -> None:
        rows.append(r)
        if "skipped" in r:
            print(f"{r['scene']:12s} {r['method']:20s} {r['setting']}: skipped ({r['skipped']})")
        else:
            miss = f", missed {r['missed']}/{r['expected']}" if "missed" in r else ""
            print(
                f"{r['scene']:12s} {r['method']:20s} {r['setting']}: {r['seconds']:.3g} s, "
                f"RMSE {r['rmse_rel']:.3g} of the truth's std{miss}",
                flush=True,
            )
        report(False)  # a stopped sweep keeps its rows

    br.sweep(args.quick, only=args.scene, repeats=args.repeats, on_row=on_row)
    rep = report(True)
    for scene in dict.fromkeys(r["scene"] for r in rows):
        _recon_plot([r for r in rows if r["scene"] == scene], out / f"reconstruction-{scene}.png")
    print(
        f"{len(rows)} rows in {rep['total_seconds']:.0f} s -> {out}/reconstruction.md, "
        f"{out}/reconstruction.json, {out}/reconstruction-SCENE.png"
    )
    return 0


def _g(x: float | None, spec: str = ".3g") -> str:
    return "—" if x is None else format(x, spec)


def _recon_markdown(rows: list[Row], info: dict[str, Any], quick: bool) -> str:
    lines = [
        f"Machine: {info['machine']} {info['processor']}, {info['cores']} cores, "
        f"Python {info['python']}, commit {info['commit']}{' (--quick)' if quick else ''}. "
        "Seconds: median wall time of the run (repeats in the JSON). RMSE: flux RMSE "
        "against the simulator's analytic flux, relative to the truth's standard deviation "
        "at the sample times (1 = no better than the mean flux); per band: lines inside the "
        "band only. Missed: true lines with amplitude ≥ the exhaustive default's CFAR "
        "threshold and no reported line within 1/W_band; spurious: reported lines that "
        "match no true line (or a second time). Amp/phase: median |Δa|/a, |Δφ| (rad) of "
        "matched lines. ★ = the default (`fluxprobe probe --fmax F`). Oracles know the "
        "true frequencies.",
    ]
    for scene in dict.fromkeys(r["scene"] for r in rows):
        rr = [r for r in rows if r["scene"] == scene]
        pulse = any(r.get("pulse") for r in rr)
        head = "| method | setting | s | freqs | RMSE | RMSE per band (photons/s) | missed | "
        head += "spurious | amp err | phase err |"
        head += " FWHM ps (true) | peak err |" if pulse else ""
        lines += ["", f"### {scene} (M = {rr[0].get('M', '?')} timestamps)", "", head]
        lines.append("|" + "---|" * (head.count("|") - 1))
        for r in rr:
            name = ("★ " if r.get("default") else "") + r["method"]
            if "skipped" in r:
                lines.append(f"| {name} | {r['setting']} | skipped: {r['skipped']} |")
                continue
            bands = ", ".join(f"{k}: {v:.3g}" for k, v in (r.get("rmse_bands") or {}).items())
            miss = f"{r['missed']}/{r['expected']}" if r.get("expected") is not None else "—"
            row = (
                f"| {name} | {r['setting']} | {r['seconds']:.3g} | {_g(r.get('frequencies'))} | "
                f"{r['rmse_rel']:.3g} | {bands or '—'} | {miss} | {_g(r.get('spurious'), 'd')} | "
                f"{_g(r.get('amp_err_rel'), '.2%')} | {_g(r.get('phase_err_rad'), '.3f')} |"
            )
            if pulse:
                p = r.get("pulse") or {}
                row += (
                    f" {_g(p.get('fwhm_ps'), '.1f')} ({_g(p.get('fwhm_true_ps'), '.1f')}) | "
                    f"{_g(p.get('peak_rel_err'), '+.1%')} |"
                )
            lines.append(row)
    return "\n".join(lines) + "\n"


def _recon_plot(rows: list[Row], path: Path) -> None:
    import matplotlib  # deferred: fast CLI startup, heavy (matplotlib), plots only

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # deferred: fast CLI startup, heavy (matplotlib), plots only

    ok = [r for r in rows if "skipped" not in r and r.get("seconds", 0) > 0]
    if not ok:
        return
    fig, ax = plt.subplots(figsize=(8, 5.5))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    markers = {"fluxrec-adaptive": "o", "fluxrec-exhaustive": "s", "seed-fluxrec-sum": "x"}
    methods = list(dict.fromkeys(r["method"] for r in ok))
    for i, m in enumerate(methods):
        rr = [r for r in ok if r["method"] == m]
        _error_time(
            ax,
            rr,
            "rmse_rel",
            colors[i % len(colors)],
            m,
            lambda r: markers.get(r["method"], "^" if r.get("uses_truth") else "d"),
            front_rows=[],
        )
        ax.plot(
            [],
            [],
            markers.get(m, "^" if rr[0].get("uses_truth") else "d"),
            color=colors[i % len(colors)],
            label=m,
        )
    real = [r for r in ok if not r.get("uses_truth")]
    _error_time(ax, [], "rmse_rel", "k", "Pareto front (oracles excluded)", str, front_rows=real)
    for r in ok:
        if r.get("default"):
            ax.loglog(
                r["seconds"],
                r["rmse_rel"],
                "*",
                color="k",
                ms=16,
                mfc="none",
                label=f"default: {r['setting']}",
            )
    for r in ok:
        if r["method"].startswith("fluxrec"):
            ax.annotate(
                r["setting"].replace("exhaustive", "ex").replace("adaptive", "ad"),
                (r["seconds"], r["rmse_rel"]),
                fontsize=5.5,
                alpha=0.7,
                xytext=(3, 2),
                textcoords="offset points",
            )
    ax.set_xlabel("wall time (s)")
    ax.set_ylabel("flux RMSE / std of the true flux")
    ax.set_title(f"{rows[0]['scene']}: reconstruction error against run time", fontsize=10)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
