"""Benchmark: ``fluxprobe image --dead-time`` against the plain image job, in one run.

Both jobs are :func:`fluxprobe.storage.imaging.image_scan` (the function ``fluxprobe image``
calls) on the same scan store and the same shared frequency set, one after the other in
this process: plain first, then with ``dead_time_s`` (seed C, Algorithm 1, per pixel; on a
lattice of ≤ 2 fundamentals the matrix-free solve of
:func:`fluxprobe.probing.imaging.deadtime.compensate_pixels`).  Default: the seed's fan
scan (E.3.1: 151×91 pixels, 0.1 s dwell; ``benchmarks/fan_scan_store.py`` writes it when
``--scan`` does not exist, not counted), its full shared set from ``--fundamentals``
(laser harmonics to 15 GHz with ±2 blade side lines, blade harmonics to 100 kHz:
4 675 frequencies) or from pooled discovery (``--fmax``), and the seed's SPAD dead time,
231 ns.  Prints JSON: wall seconds of each job, the ratio, the stages, the load average
before and after each job (the machine is shared), photons per pixel, the dead-time
method and the largest condition number.

    nice -n 5 .venv/bin/python benchmarks/deadtime_image.py --scan /tmp/fan151.zarr
    nice -n 5 .venv/bin/python benchmarks/deadtime_image.py --scan /tmp/fan151.zarr --rows 40:49

``--rows A:B`` first copies scan rows A…B−1 (scan order, with their markers and start
ticks) into a smaller store beside ``--scan`` and measures that: the per-pixel costs of a
seed-size scan on a shared machine in minutes rather than an hour.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np


def subset_rows(src_path: Path, rows: str) -> Path:
    """Copy scan rows ``A:B`` of a store into ``<src>-rowsA-B.zarr`` (reused if present)."""
    from fluxprobe.storage import ScanWriter, open_scan

    r0, r1 = (int(v) for v in rows.split(":"))
    out = src_path.with_name(f"{src_path.stem}-rows{r0}-{r1}.zarr")
    if out.exists():
        return out
    src = open_scan(src_path)
    if not 0 <= r0 < r1 <= src.ny:
        raise SystemExit(f"--rows {rows}: the scan has rows 0…{src.ny - 1}")
    if src.pattern == "serpentine" and r0 % 2:
        raise SystemExit("--rows: start at an even row of a serpentine scan")
    nx, meta = src.nx, {"scene": src.attrs.get("scene"), "rows_of": [str(src.path), r0, r1]}
    pos = src.positions
    with ScanWriter(out, nx, r1 - r0, src.resolution, src.dwell_time_s, pattern=src.pattern,
                    metadata=meta) as w:  # fmt: skip
        for j in range(nx * (r1 - r0)):
            i = r0 * nx + j
            mt, mc = src.pixel_markers(i) if src.has_markers else (None, None)
            w.write_pixel(j, src.pixel_ticks(i), tuple(pos[i]), marker_ticks=mt,
                          marker_channels=mc, start_ns=src.pixel_start_ns(i),
                          start_tick=src.pixel_start_tick(i))  # fmt: skip
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scan", type=Path, default=Path(tempfile.gettempdir()) / "fan151.zarr")
    ap.add_argument("--nx", type=int, default=151)
    ap.add_argument("--ny", type=int, default=91)
    ap.add_argument("--dwell", type=float, default=0.1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--dead-time", type=float, default=231e-9, help="seconds (default 231e-9)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--cross-orders", type=int, default=2)
    ap.add_argument(
        "--fundamentals", default="19999999.99972,107.99967",
        help="expand these (Hz, comma-separated; default the fan's, as pooled discovery "
        "finds them); 'none' with --fmax to discover",
    )  # fmt: skip
    ap.add_argument("--fmax", type=float, default=None, help="pooled discovery to FMAX Hz")
    ap.add_argument("--rows", default=None, metavar="A:B", help="measure scan rows A…B-1 only")
    ap.add_argument(
        "--noise", default=None,
        help="ImagePlan.dead_time_noise (default the plan's; 'none': the 1e-9 residual solve)",
    )  # fmt: skip
    args = ap.parse_args(argv)

    from fluxprobe.storage import open_scan
    from fluxprobe.storage.imaging import ImagePlan, image_scan

    sim_s = None
    if not args.scan.exists():
        import sys

        sys.path.insert(0, str(Path(__file__).parent))
        from fan_scan_store import main as write_store

        t = time.perf_counter()
        write_store([str(args.scan), "--nx", str(args.nx), "--ny", str(args.ny),
                     "--dwell", str(args.dwell), "--seed", str(args.seed)])  # fmt: skip
        sim_s = time.perf_counter() - t
    full = open_scan(args.scan)
    full_counts = np.asarray(full.counts)
    if args.rows:
        args.scan = subset_rows(args.scan, args.rows)
    scan = open_scan(args.scan)
    counts = np.asarray(scan.counts)
    kw = {"cross_orders": args.cross_orders, "workers": args.workers}
    if args.fmax:
        kw["fmax_hz"] = args.fmax
    else:
        kw["fundamentals"] = [float(v) for v in args.fundamentals.split(",")]
    tmp = Path(tempfile.mkdtemp(prefix="deadtime_image_"))
    jobs = {}
    dead = {"dead_time_s": args.dead_time}
    if args.noise is not None:
        dead["dead_time_noise"] = None if args.noise == "none" else float(args.noise)
    for name, extra in (("plain", {}), ("dead_time", dead)):
        load0 = os.getloadavg()
        w0, c0 = time.perf_counter(), time.process_time()
        summary = image_scan(
            args.scan, tmp / f"{name}.zarr", ImagePlan(**kw, **extra), overwrite=True
        )
        jobs[name] = {
            "wall_s": round(time.perf_counter() - w0, 2),
            "cpu_s": round(time.process_time() - c0, 2),
            "stages_s": {k: round(v, 2) for k, v in summary["seconds"].items()},
            "load_before": [round(v, 2) for v in load0],
            "load_after": [round(v, 2) for v in os.getloadavg()],
            "n_frequencies": summary["n_frequencies"],
            "fundamentals_hz": summary["fundamentals_hz"],
        }
    from fluxprobe.storage.image import open_image

    plan = open_image(tmp / "dead_time.zarr").attrs["plan"]["dead_time"]
    commit = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    report = {
        "machine": f"{platform.machine()} {os.cpu_count()} cores {platform.node()}",
        "commit": commit,
        "scan": f"{scan.nx}x{scan.ny} at {scan.dwell_time_s} s ({scan.path})",
        "photons_per_pixel": {
            "median": float(np.median(counts)),
            "p95": float(np.percentile(counts, 95)),
            "max": int(counts.max()),
        },
        "whole_scan": {
            "size": f"{full.nx}x{full.ny}",
            "photons_per_pixel_median": float(np.median(full_counts)),
            "p95": float(np.percentile(full_counts, 95)),
            "max": int(full_counts.max()),
        },
        "rows": args.rows,
        "simulation_wall_s": sim_s,
        "dead_time_s": args.dead_time,
        "workers": args.workers,
        "frequency_set": f"pooled discovery to {args.fmax:g} Hz"
        if args.fmax
        else f"fundamentals {args.fundamentals}",
        "dead_time_plan": plan,
        "jobs": jobs,
        "plain_s": jobs["plain"]["wall_s"],
        "dead_time_image_s": jobs["dead_time"]["wall_s"],
        "ratio": round(jobs["dead_time"]["wall_s"] / jobs["plain"]["wall_s"], 2),
    }
    print(json.dumps(report, indent=1))
    print(
        f"plain {report['plain_s']:.1f} s, dead time {report['dead_time_image_s']:.1f} s: "
        f"{report['ratio']:.2f}x"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
