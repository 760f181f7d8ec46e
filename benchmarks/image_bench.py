"""Benchmark: imaging the seed's fan scan (E.3.1: 151×91 pixels, 0.1 s per pixel).

Simulates a subset of the scan's pixels (spread over the image) with the simulated lab,
probes them at the shared lattice set (laser harmonics to 15 GHz, blade harmonics to
100 kHz, ±``--cross-orders`` side lines) with the chosen engine, and extrapolates the
per-pixel time to the whole scan.  Times are CPU seconds of this process (``process_time``,
single-threaded engines: insensitive to other users of a shared machine) and wall seconds.

    .venv/bin/python benchmarks/image_bench.py --pixels 200
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import time

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nx", type=int, default=151)
    ap.add_argument("--ny", type=int, default=91)
    ap.add_argument("--dwell", type=float, default=0.1)
    ap.add_argument("--pixels", type=int, default=100, help="pixels simulated and probed")
    ap.add_argument("--cross-orders", type=int, default=2)
    ap.add_argument("--engine", default="lattice", choices=("lattice", "direct", "opencl"))
    ap.add_argument("--direct-pixels", type=int, default=2, help="also time the direct sum")
    args = ap.parse_args(argv)

    from fluxprobe.drivers.sim_lab import LabPhotonSource
    from fluxprobe.probing.imaging import expand_lattice, frame_means, probe_pixels
    from fluxprobe.probing.simulate.lab import FanLab
    from fluxprobe.storage.scan import scan_order

    lab = FanLab()
    src = LabPhotonSource(lab, start_phase="aligned")
    n_all = args.nx * args.ny
    pick = np.linspace(0, n_all - 1, min(args.pixels, n_all)).round().astype(int)
    ix, iy = scan_order(args.nx, args.ny, "serpentine")
    xs = np.linspace(*lab.x_range_deg, args.nx)
    ys = np.linspace(*lab.y_range_deg, args.ny)
    n_exp = round(args.dwell / 4e-12)
    t = time.perf_counter()
    ticks = []
    for i in pick:
        src.set_position(float(xs[ix[i]]), float(ys[iy[i]]))
        ticks.append(src.photons(0, n_exp)[0])
    sim_s = time.perf_counter() - t
    counts = np.array([v.size for v in ticks])
    fs = expand_lattice([20e6, 108.0], harmonic_max_hz=[15e9, 1e5], cross_orders=args.cross_orders)

    def timed(fn):
        c0, w0 = time.process_time(), time.perf_counter()
        out = fn()
        return out, time.process_time() - c0, time.perf_counter() - w0

    pc, cpu, wall = timed(
        lambda: probe_pixels(ticks, fs, resolution_s=4e-12, window_s=args.dwell, engine=args.engine)
    )
    per_px = cpu / len(ticks)
    _, rcpu, _ = timed(
        lambda: frame_means(
            pc.dc, fs.frequencies, pc.coefficients, start_s=0, fps=1e3, n_frames=100
        )
    )
    out = {
        "machine": f"{platform.machine()} {platform.processor() or ''} {platform.node()}".strip(),
        "commit": subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True
        ).stdout.strip(),
        "scan": f"{args.nx}x{args.ny} at {args.dwell} s",
        "pixels_measured": int(len(ticks)),
        "photons_per_pixel": {
            "median": float(np.median(counts)),
            "max": int(counts.max()),
            "min": int(counts.min()),
        },
        "n_frequencies": fs.size,
        "engine": args.engine,
        "simulation_wall_s": sim_s,
        "probe_cpu_s_per_pixel": per_px,
        "probe_wall_s_per_pixel": wall / len(ticks),
        "render_1kfps_100_frames_cpu_s_per_pixel": rcpu / len(ticks),
        "extrapolated_probe_cpu_s_full_scan": per_px * n_all,
        "extrapolated_render_cpu_s_full_scan": rcpu / len(ticks) * n_all,
    }
    if args.direct_pixels:
        bright = list(np.argsort(-counts)[: args.direct_pixels])
        _, dcpu, _ = timed(
            lambda: probe_pixels(
                [ticks[i] for i in bright], fs, resolution_s=4e-12, window_s=args.dwell,
                engine="direct",
            )
        )  # fmt: skip
        out["direct_cpu_s_per_bright_pixel"] = dcpu / len(bright)
        out["direct_photons"] = [int(counts[i]) for i in bright]
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
