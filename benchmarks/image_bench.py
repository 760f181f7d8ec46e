"""Benchmark: imaging the seed's fan scan end to end (E.3.1: 151×91 pixels, 0.1 s per pixel).

One real run (or ``--runs N``, median) of :func:`fluxprobe.storage.imaging.image_scan`, the
function ``fluxprobe image`` calls: read the scan store, discover the frequencies — with
``--fmax F`` the default pooled discovery of ``fluxprobe image --fmax F``
(:func:`fluxprobe.probing.imaging.discover_set`: the slow band summed over the pixels, the
whole axis to F on a short window of the brightest), otherwise on the brightest pixel
(exhaustive bands ``0:5000`` and ``0:2e8@0.002``: the blades and the laser) — expand the
shared set (laser harmonics to 15 GHz, blade harmonics to 100 kHz,
±``--cross-orders`` side lines), align, probe every pixel with the batched lattice engine
(``--workers`` threads, finufft ``nthreads=1`` per thread) and write the image store.
Wall-clock seconds per stage and in total; the machine's load average before and after
(the machine is shared).  The scan store is simulated first when ``--scan`` does not
exist (its simulation time is reported separately and not counted).

    .venv/bin/python benchmarks/image_bench.py --scan /tmp/fan151.zarr --runs 2
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np


def simulate(path: Path, nx: int, ny: int, dwell: float, seed: int) -> float:
    """Write the fan scan store (``benchmarks/fan_scan_store.py``); wall seconds."""
    import sys

    sys.path.insert(0, str(Path(__file__).parent))
    from fan_scan_store import main as write_store

    t = time.perf_counter()
    write_store([str(path), "--nx", str(nx), "--ny", str(ny), "--dwell", str(dwell),
                 "--seed", str(seed)])  # fmt: skip
    return time.perf_counter() - t


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scan", type=Path, default=Path(tempfile.gettempdir()) / "fan151.zarr")
    ap.add_argument("--nx", type=int, default=151)
    ap.add_argument("--ny", type=int, default=91)
    ap.add_argument("--dwell", type=float, default=0.1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--runs", type=int, default=1)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--cross-orders", type=int, default=2)
    ap.add_argument(
        "--fundamentals", default=None, help="skip discovery: expand these (Hz, comma-separated)"
    )
    ap.add_argument(
        "--fmax", type=float, default=None, help="pooled discovery to FMAX Hz (image --fmax)"
    )
    ap.add_argument("--out", type=Path, default=None, help="image store (default: a temp dir)")
    args = ap.parse_args(argv)

    from fluxprobe.probing.plan import parse_band
    from fluxprobe.storage import open_scan
    from fluxprobe.storage.imaging import ImagePlan, image_scan

    sim_s = None
    if not args.scan.exists():
        sim_s = simulate(args.scan, args.nx, args.ny, args.dwell, args.seed)
    scan = open_scan(args.scan)
    counts = np.asarray(scan.counts)
    kw = {"cross_orders": args.cross_orders, "workers": args.workers}
    if args.fundamentals:
        kw["fundamentals"] = [float(v) for v in args.fundamentals.split(",")]
    elif args.fmax:
        kw["fmax_hz"] = args.fmax
    else:
        kw["bands"] = [parse_band("0:5000"), parse_band("0:2e8@0.002")]
        kw["discovery_pixels"] = 1
    out = args.out or Path(tempfile.mkdtemp(prefix="image_bench_")) / "image.zarr"
    runs = []
    for _ in range(args.runs):
        load0 = os.getloadavg()
        w0, c0 = time.perf_counter(), time.process_time()
        summary = image_scan(args.scan, out, ImagePlan(**kw), overwrite=True)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        disc = summary.get("discovery")
        runs.append(
            {
                "wall_s": wall,
                "cpu_s": cpu,
                "stages_s": summary["seconds"],
                "discovery_s": disc.get("seconds") if isinstance(disc, dict) else None,
                "fundamentals_hz": summary["fundamentals_hz"],
                "load_before": [round(v, 2) for v in load0],
                "load_after": [round(v, 2) for v in os.getloadavg()],
            }
        )
    commit = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    report = {
        "machine": f"{platform.machine()} {os.cpu_count()} cores {platform.node()}",
        "commit": commit,
        "scan": f"{scan.nx}x{scan.ny} at {scan.dwell_time_s} s ({scan.path})",
        "photons_per_pixel": {
            "median": float(np.median(counts)),
            "p5": float(np.percentile(counts, 5)),
            "p95": float(np.percentile(counts, 95)),
            "max": int(counts.max()),
        },
        "simulation_wall_s": sim_s,
        "n_frequencies": summary["n_frequencies"],
        "fundamentals_hz": summary["fundamentals_hz"],
        "alignment": summary["alignment"]["method"],
        "workers": args.workers,
        "discovery": "given"
        if args.fundamentals
        else f"pooled to {args.fmax:g} Hz"
        if args.fmax
        else "bands 0:5000, 0:2e8@0.002 on 1 pixel",
        "runs": runs,
        "median_wall_s": statistics.median(r["wall_s"] for r in runs),
        "median_plan_s": statistics.median(r["stages_s"]["plan"] for r in runs),
        "image_store": str(out),
    }
    print(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
