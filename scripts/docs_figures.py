"""Make every figure of the documentation site from the simulated lab.

Run by the site's build hook (``docs/hooks/build.py``) when a figure is missing, or by hand::

    .venv/bin/python scripts/docs_figures.py [--force] [--out docs/gen/figures]

Each figure comes from the ``fluxprobe`` command line or the public Python API on a
simulated scene, as a user would make it; nothing is drawn by hand.  The figures and the
facts the pages quote from them (``figures.json``) land in a gitignored folder.  The whole
run is kept short (the docs build waits for it): the demo runs with ``--quick`` and the
imaging tutorial scans a small grid.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "docs" / "gen" / "figures"

# what the pages include; the build hook regenerates when any is missing
FIGURES = (
    "demo_spectrum.png",
    "demo_timescales.png",
    "ptu_spectrum.png",
    "ptu_plot.png",
    "fan_sheet.png",
    "fan_zoom.png",
    "method_lobes.png",
    "ptu-components.md",
    "figures.json",
)


def _cli(*argv) -> None:
    from fluxprobe.cli.main import main

    code = main([str(a) for a in argv])
    if code != 0:
        raise SystemExit(f"docs_figures: fluxprobe {' '.join(map(str, argv))} exited {code}")


def demo(out: Path, work: Path, facts: dict) -> None:
    """Getting started: the demo's two plots (``fluxprobe demo --quick``)."""
    _cli("demo", "--quick", "-q", "--output", work / "demo")
    (out / "demo_spectrum.png").write_bytes((work / "demo" / "spectrum.png").read_bytes())
    (out / "demo_timescales.png").write_bytes((work / "demo" / "timescales.png").read_bytes())
    s = json.loads((work / "demo" / "summary.json").read_text())
    facts["demo"] = {
        k: s[k]
        for k in (
            "n_frequencies",
            "n_true_lines",
            "n_true_found",
            "n_spurious",
            "median_rel_amplitude_error",
            "runtime_seconds",
        )
    }


def ptu(out: Path, work: Path, facts: dict) -> None:
    """Tutorial: a simulated stream written as a PicoHarp T2 PTU file, then probed."""
    import os

    import numpy as np

    from fluxprobe.storage.ptu import write_ptu

    here = Path.cwd()
    os.chdir(work)  # the plots' titles name the input file as the user typed it
    try:
        _cli("simulate", REPO / "probing" / "scenes" / "tones.json", "-o", "tones.npy")
        meta = json.loads(Path("tones.json").read_text())
        ticks = np.load("tones.npy")
        # on detector input 1 (a PicoHarp 300 T2 record's channel 0 is its sync input)
        ones = np.ones(ticks.size, dtype=np.uint8)
        write_ptu("tones.ptu", ticks, meta["resolution_s"], channels=ones,
                  exposure_s=meta["exposure_s"])  # fmt: skip
        _cli("probe", "tones.ptu", "--channel", "1", "--band", "0:1e5", "-q",
             "-o", "r.json", "--plot", out / "ptu_spectrum.png")  # fmt: skip
        _cli("plot", "r.json", "-o", out / "ptu_plot.png")
        r = json.loads(Path("r.json").read_text())
    finally:
        os.chdir(here)
    truth = [t["frequency_hz"] for t in meta["scene"]["sources"][0]["tones"]]
    window = r["bands"][0]["window"]
    rows = [
        "| frequency (Hz) | amplitude (photons/s) | phase (rad) | the scene's tone (within 1/W) |",
        "|---|---|---|---|",
    ]
    for c in sorted(r["components"], key=lambda c: c["frequency"]):
        near = [f for f in truth if abs(f - c["frequency"]) <= 1.0 / window]
        tone = f"{near[0]} Hz" if near else "none: a false alarm"
        rows.append(
            f"| {c['frequency']:.3f} | {c['amplitude']:,.0f} | {c['phase']:+.3f} | {tone} |"
        )
    (out / "ptu-components.md").write_text("\n".join(rows) + "\n")
    facts["ptu"] = {
        "n_timestamps": r["n_timestamps"],
        "exposure": r["exposure"],
        "exposure_source": r["exposure_source"],
        "dc": r["dc"],
        "n_components": len(r["components"]),
        "true_tones_hz": truth,
    }


def imaging(out: Path, work: Path, facts: dict) -> None:
    """Tutorial: a small simulated fan scan → image store → rendered sheets."""
    scan, img = work / "fan_scan.zarr", work / "fan.zarr"
    _cli("scan", "--nx", 20, "--ny", 14, "--dwell", 0.02, "--fast", "-q", "-o", scan)
    _cli("image", scan, "-o", img, "--fundamentals", "20e6,108")
    _cli("render", img, "--fps", "1e3,250e9", "--start", "0,10.45e-9", "--step",
         "1.5e-3,0.45e-9", "--frames", 6, "--scale", 8, "--norm", 99.7,
         "-o", out / "fan_sheet.png")  # fmt: skip
    _cli("render", img, "--zoom", "1e3:250e9", "--start", "10.45e-9", "--frames", 6,
         "--scale", 8, "-o", work / "zoom")  # fmt: skip
    _tile(sorted((work / "zoom").glob("*.png")), out / "fan_zoom.png")
    facts["imaging"] = {"nx": 20, "ny": 14, "dwell_s": 0.02}


def _tile(pngs: list[Path], dest: Path) -> None:
    """Put the frames that ``render`` wrote side by side, as they are (no redrawing)."""
    import matplotlib.image as mpimg
    import numpy as np

    frames = [mpimg.imread(p) for p in pngs]
    h = max(f.shape[0] for f in frames)
    gap = np.ones((h, 6, frames[0].shape[2]), dtype=frames[0].dtype)
    row = []
    for f in frames:
        pad = np.ones((h - f.shape[0], *f.shape[1:]), dtype=f.dtype)
        row += [np.concatenate([f, pad]), gap]
    mpimg.imsave(dest, np.concatenate(row[:-1], axis=1))


def method(out: Path, work: Path, facts: dict) -> None:
    """How it works: |2 p_f| around a tone, the 0.6/W grid, and the CFAR threshold."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from fluxprobe import probe, scene_from_dict, simulate
    from fluxprobe.probing.cfar import power_threshold

    f0, W = 1234.5, 0.1
    scene = scene_from_dict(
        {
            "name": "one tone",
            "exposure_s": W,
            "resolution_s": 4e-12,
            "seed": 3,
            "sources": [
                {
                    "type": "sinusoids",
                    "dc_cps": 1e5,
                    "tones": [{"frequency_hz": f0, "amplitude_cps": 2e4, "phase_rad": 0.3}],
                }
            ],
        }  # fmt: skip
    )
    stream = simulate(scene)
    fine = np.linspace(f0 - 40 / W, f0 + 40 / W, 1201)
    grid = np.arange(np.ceil((f0 - 40 / W) / (0.6 / W)), (f0 + 40 / W) / (0.6 / W)) * 0.6 / W
    pf = probe(stream, fine)
    pg = probe(stream, grid)
    alpha = 1.0 / 16_667  # α = 1/#freqs of a 0:1e5 band at 0.6/W
    thr = 2 * np.sqrt(power_threshold(alpha, stream.n, W))  # as an amplitude
    fig, ax = plt.subplots(figsize=(8, 3.4), dpi=110)
    ax.plot(fine - f0, 2 * np.abs(pf), lw=0.8, color="0.5", label="|2 p_f|, continuous f")
    ax.plot(grid - f0, 2 * np.abs(pg), "o", ms=3.5, color="C0", label="scan grid, Δf = 0.6/W")
    ax.axhline(thr, color="C3", lw=1, ls="--", label=f"CFAR threshold, α = 1/{1 / alpha:.0f}")
    ax.axhline(2e4, color="C2", lw=1, ls=":", label="true amplitude 20 kcps")
    ax.set_xlabel(f"f − {f0} Hz  (W = {W:g} s, {stream.n:,} photons)")
    ax.set_ylabel("photons/s")
    ax.set_yscale("log")
    ax.set_ylim(thr / 30, 1e5)
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    fig.savefig(out / "method_lobes.png")
    plt.close(fig)
    facts["method"] = {"n": int(stream.n), "threshold": float(thr), "alpha": alpha}


def _run(names: tuple[str, ...], out: Path) -> dict:
    """Run the named steps in this process (a worker of :func:`main`)."""
    steps = {"demo": demo, "ptu": ptu, "imaging": imaging, "method": method}
    facts: dict = {"seconds": {}}
    with tempfile.TemporaryDirectory(prefix="fluxprobe-docs-") as tmp:
        for name in names:
            t0 = time.perf_counter()
            steps[name](out, Path(tmp), facts)
            facts["seconds"][name] = round(time.perf_counter() - t0, 2)
    return facts


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--force", action="store_true", help="remake figures that exist")
    args = ap.parse_args(argv)
    out = args.out
    if not args.force and all((out / f).exists() for f in FIGURES):
        return 0
    out.mkdir(parents=True, exist_ok=True)
    t_all = time.perf_counter()
    # the steps are independent: two processes, about equal halves, on the two cores
    groups = (("imaging",), ("demo", "ptu", "method"))
    with ProcessPoolExecutor(max_workers=2, mp_context=mp.get_context("spawn")) as pool:
        parts = [pool.submit(_run, group, out) for group in groups]
        facts: dict = {"seconds": {}}
        for part in parts:
            got = part.result()
            facts["seconds"].update(got.pop("seconds"))
            facts.update(got)
    facts["seconds"]["total"] = round(time.perf_counter() - t_all, 2)
    (out / "figures.json").write_text(json.dumps(facts, indent=1))
    print(f"docs figures: {facts['seconds']} -> {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
