"""Write a simulated fan scan store (seed E.3.1 scene) for ``fluxprobe image`` / ``render``.

Every pixel starts at lab time 0 (``start_phase="aligned"``: the store has a common time
origin by construction, recorded in its ``scene`` metadata), so the image needs no marker
records.  Serpentine order, the fan lab's field of view.

    .venv/bin/python benchmarks/fan_scan_store.py fan_scan.zarr --nx 48 --ny 32 --dwell 0.1
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("output")
    ap.add_argument("--nx", type=int, default=48)
    ap.add_argument("--ny", type=int, default=32)
    ap.add_argument("--dwell", type=float, default=0.1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--overwrite", action="store_true")
    ap.add_argument("--filter", choices=("none", "red", "green", "blue"), default="none")
    args = ap.parse_args(argv)

    from fluxprobe.drivers.sim_lab import LabPhotonSource
    from fluxprobe.probing.simulate.lab import FanLab
    from fluxprobe.storage import ScanWriter, scan_order

    lab = FanLab(seed=args.seed)
    lab.set_filter(args.filter)
    src = LabPhotonSource(lab, start_phase="aligned")
    ix, iy = scan_order(args.nx, args.ny, "serpentine")
    xs = np.linspace(*lab.x_range_deg, args.nx)
    ys = np.linspace(*lab.y_range_deg, args.ny)
    n_exp = math.ceil(args.dwell / 4e-12 - 1e-9)
    meta = {
        "scene": {"lab": "fan", "seed": args.seed, "start_phase": "aligned", "filter": args.filter},
        "filter": args.filter,
    }
    t0 = time.perf_counter()
    with ScanWriter(
        args.output, args.nx, args.ny, 4e-12, args.dwell, pattern="serpentine",
        x_range=list(lab.x_range_deg), y_range=list(lab.y_range_deg), metadata=meta,
        overwrite=args.overwrite,
    ) as w:  # fmt: skip
        for i in range(args.nx * args.ny):
            x, y = float(xs[ix[i]]), float(ys[iy[i]])
            src.set_position(x, y)
            w.write_pixel(i, src.photons(0, n_exp)[0], (x, y))
    print(f"{args.output}: {args.nx}x{args.ny} pixels in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
