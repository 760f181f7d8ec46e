"""``fluxprobe demo``: the main job on the simulated lab (a Figure-1-like scene, E.2.1).

A single free-running SPAD pixel sees a projector refreshing at 58.7 Hz, a bulb flickering
at 900 Hz and two unsynchronised picosecond lasers (≈3 MHz and ≈40 MHz, 83 ps FWHM) for
one second; 770k photons are thinned to 77k (p = 0.1), as in the seed.  The stream is probed
with the seed's multi-band scheme — 0–3 MHz at 1 Hz on the whole second, 3 MHz–10 GHz at
6 Hz on the first 100 ms (≈1.7·10⁹ frequencies) — and the demo writes

* ``spectrum.png`` — each band's spectrum with its CFAR threshold, the components and the
  simulator's true lines;
* ``timescales.png`` — the reconstructed flux over 1 s, 5.5 ms, 1 µs and 2.7 ns (centred at
  500.983 ms, low-passed at 5 kHz, 100 kHz, 5 GHz and 1.8 THz), against the true flux;
* ``result.json`` (the ``fluxprobe probe`` format), ``stream.npy`` + ``stream.json``, and
  ``summary.json`` with the accuracy figures printed at the end.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ._common import DEFAULT_CAP, Progress, help_fields, write_json

if TYPE_CHECKING:
    import numpy as np

    from fluxprobe.probing.flux import FluxFunction
    from fluxprobe.probing.scan import ScanResult
    from fluxprobe.probing.simulate import Scene
    from fluxprobe.probing.stream import Stream


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "demo",
        help="simulate a Figure-1-like scene, probe it, and write spectrum/flux PNGs",
        description=__doc__.split("\n\n")[0],
    )
    p.add_argument("--output", "-o", default="demo-out", help="output folder (default demo-out)")
    p.add_argument("--scene", default=None, help="scene file (default: the built-in figure1)")
    p.add_argument(
        "--high-band-max",
        type=float,
        default=10e9,
        help="upper edge of the high band in Hz (default 10e9)",
    )
    p.add_argument(
        "--quick", action="store_true", help="a smaller run for tests: high band up to 500 MHz"
    )
    cap = p.add_argument(
        "--max-frequencies",
        type=float,
        default=None,
        metavar="N",
        help="refuse a plan of more than N frequencies (default %(cap)s; the demo's is 1.7e9)",
    )
    help_fields(cap, cap=DEFAULT_CAP)
    p.add_argument(
        "--sharp",
        action="store_true",
        help="draw the plain sum of the components (may ring below zero) instead of the "
        "flux under non-negative kernels",
    )
    p.add_argument("--quiet", "-q", action="store_true")
    p.set_defaults(func=run)


def builtin_scene_path(name: str = "figure1") -> Path:
    """A built-in scene file (the package installs as a folder, so a file path)."""
    from importlib import resources  # deferred: fast CLI startup (importlib.resources)

    return Path(str(resources.files("fluxprobe.probing").joinpath("scenes", f"{name}.json")))


def run(args: argparse.Namespace) -> int:

    from fluxprobe.probing.nufft import NufftSettings  # deferred: fast CLI startup
    from fluxprobe.probing.plan import parse_band  # deferred: fast CLI startup
    from fluxprobe.probing.scan import fluxrec  # deferred: fast CLI startup
    from fluxprobe.probing.simulate import load_scene, simulate  # deferred: fast CLI startup

    from .. import plots  # deferred: fast CLI startup

    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    scene = load_scene(args.scene or builtin_scene_path())
    say = (lambda *a: None) if args.quiet else print
    t0 = time.perf_counter()
    stream = simulate(scene)
    say(
        f"simulated {stream.n:,} timestamps over {stream.exposure_s:g} s "
        f"({time.perf_counter() - t0:.2f} s)"
    )
    _save_stream(out, scene, stream)
    fmax = 500e6 if args.quick else args.high_band_max
    bands = [parse_band("0:3e6"), parse_band(f"3e6:{fmax:g}@0.1")]
    bar = Progress("probe", enabled=False if args.quiet else None)
    from fluxprobe.storage.pipeline import DEFAULT_MAX_FREQUENCIES  # deferred: fast CLI startup

    cap = args.max_frequencies or DEFAULT_MAX_FREQUENCIES
    res = fluxrec(
        stream, bands, settings=NufftSettings(eps=1e-9), progress=bar, max_frequencies=cap
    )
    bar.close()
    result = res.to_dict()
    result["input"] = str(out / "stream.npy")
    write_json(out / "result.json", result)
    say(
        f"probed {sum(b.count for b in res.bands):,} frequencies in {res.runtime_s:.1f} s: "
        f"{len(res.components)} components"
    )

    # ---- accuracy against the simulator's analytic flux
    dc_true, truth = scene.detected_lines(fmax)
    flux = res.flux_function()
    summary = _compare(flux, dc_true, truth, res)
    summary["runtime_seconds"] = res.runtime_s
    summary["n_frequencies"] = int(sum(b.count for b in res.bands))
    write_json(out / "summary.json", summary)

    plots.plot_spectrum(
        res,
        out / "spectrum.png",
        truth_lines=truth,
        title=f"{scene.name or 'scene'}: spectrum, CFAR thresholds, detections",
    )

    sharp = bool(getattr(args, "sharp", False))
    panels = _timescales(scene, stream, flux, out / "timescales.png", sharp)
    summary["timescales"] = panels
    summary["shown"] = "sharp: may ring below zero" if sharp else flux.label
    write_json(out / "summary.json", summary)
    say(
        f"true lines found: {summary['n_true_found']} of {summary['n_true_lines']} "
        f"({summary['n_detectable_found']}/{summary['n_true_detectable']} of those with "
        f"≥ 1.5× threshold energy); spurious components: {summary['n_spurious']}"
    )
    say(
        f"median |amplitude error| {summary['median_rel_amplitude_error']:.3%}, "
        f"median |phase error| {summary['median_phase_error_rad']:.3f} rad"
    )
    say(f"wrote {out}/spectrum.png, {out}/timescales.png, {out}/result.json")
    return 0


def _save_stream(out: Path, scene: Scene, stream: Stream) -> None:
    """``stream.npy`` (the ticks) and ``stream.json`` (tick, exposure, count, the scene)."""
    import numpy as np  # deferred: fast CLI startup, heavy (numpy)

    np.save(out / "stream.npy", stream.ticks)
    (out / "stream.json").write_text(
        json.dumps(
            {
                "resolution_s": stream.resolution_s,
                "exposure_s": stream.exposure_s,
                "n_timestamps": stream.n,
                "scene": scene.model_dump(mode="json"),
            },
            indent=1,
        )
    )


def _timescales(
    scene: Scene, stream: Stream, flux: FluxFunction, path: Path, sharp: bool
) -> list[dict[str, Any]]:
    """The demo's four-timescale figure against the simulator's truth under each panel's
    own anti-aliasing; the panels' statistics (:func:`plots.plot_timescales`)."""
    import numpy as np  # deferred: fast CLI startup, heavy (numpy)

    from fluxprobe.probing.flux import FluxFunction  # deferred: fast CLI startup

    from .. import plots  # deferred: fast CLI startup

    def truth_flux(t: np.ndarray, fc: float) -> np.ndarray:
        # the truth under the same anti-aliasing as the panel: brick wall (sharp) or
        # sinc² smoothing (shown); at 1.8 THz the analytic flux itself
        if fc > 100e9:
            return scene.detected_flux(t)
        d, ls = scene.detected_lines(fc)
        ff = FluxFunction.from_lines(d, ls)
        if not sharp:
            ff = ff.smooth(fc)
        t = np.asarray(t)
        return ff.evaluate(t - t[0], origin=repr(float(t[0])))

    center = 0.500983 if stream.exposure_s >= 1.0 else stream.exposure_s / 2
    return plots.plot_timescales(
        flux,
        path,
        windows=[stream.exposure_s, 5.5e-3, 1e-6, 2.7e-9],
        center_s=center,
        cutoffs_hz=[5e3, 100e3, 5e9, 1.8e12],
        exposure_s=stream.exposure_s,
        truth=truth_flux,
        title="Reconstructed flux at four timescales (probing vs simulator truth)",
        sharp=sharp,
    )


def _compare(
    flux: FluxFunction,
    dc_true: float,
    truth: list[tuple[float, float, float]],
    res: ScanResult,
) -> dict[str, Any]:
    """Match components to true lines (nearest within 1/W of the component's band)."""
    import numpy as np  # deferred: fast CLI startup, heavy (numpy)

    tf = np.array([f for f, _, _ in truth])
    ta = np.array([a for _, a, _ in truth])
    tp = np.array([p for _, _, p in truth])
    found, amp_err, ph_err, spurious = set(), [], [], 0
    for b, c in res.components:
        w = res.bands[b].window_s
        if tf.size == 0:
            spurious += 1
            continue
        j = int(np.argmin(np.abs(tf - c.frequency)))
        if abs(tf[j] - c.frequency) <= 1.0 / w:
            found.add(j)
            amp_err.append(abs(c.amplitude - ta[j]) / ta[j])
            ph_err.append(abs(np.angle(np.exp(1j * (c.phase - tp[j])))))
        else:
            spurious += 1
    # a true line is "detectable" if its energy is ≥ 1.5× its band's threshold energy
    detectable = set()
    for j, (f, a, _) in enumerate(truth):
        for band in res.bands:
            if band.owns(np.asarray(f)):
                e = 2 * band.window_s**2 * (a / 2) ** 2 / band.window.n
                if e > 1.5 * (-2 * np.log(band.alpha)):
                    detectable.add(j)
                break
    return {
        "dc_true": dc_true,
        "dc": flux.dc,
        "n_true_lines": int(tf.size),
        "n_true_detectable": len(detectable),
        "n_true_found": len(found),
        "n_detectable_found": len(found & detectable),
        "n_spurious": int(spurious),
        "median_rel_amplitude_error": float(np.median(amp_err)) if amp_err else float("nan"),
        "median_phase_error_rad": float(np.median(ph_err)) if ph_err else float("nan"),
    }
