"""Direct-sum probing speed: ns per (frequency × timestamp) element, OpenCL vs numpy.

Usage::

    python benchmarks/opencl_bench.py [--ticks 8192] [--freqs 4096] [--repeats 5]
                                      [--device pocl:0]

Times :meth:`probing.opencl.OpenCLEngine.probe_words`, ``probe_grid`` and ``probe_pixels``
in both precisions and the numpy reference :func:`probing.probe.probe_words` (on a smaller
problem: it is ~50 ns/element), after one warm-up call (kernel build), and prints a markdown
table of medians with the machine and the git commit.  The "error" column is the largest
deviation from the numpy reference over the first 64 frequencies, in units of the noise
level √M/W.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import time
from pathlib import Path

import numpy as np

from fluxprobe.probing.direct import probe_words as reference
from fluxprobe.probing.phase import grid_words


def _machine() -> str:
    cpu = platform.processor() or "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} logical CPUs, {platform.system()} {platform.release()}"


def _commit() -> str:
    root = Path(__file__).resolve().parent.parent
    try:
        sha = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, text=True,
                             capture_output=True, check=True).stdout.strip()  # fmt: skip
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "probing/opencl"],
                               cwd=root, text=True, capture_output=True).stdout.strip()  # fmt: skip
        return sha + (" (probing/opencl modified)" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _median_s(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=8192, help="timestamps M (OpenCL runs)")
    ap.add_argument("--freqs", type=int, default=4096, help="frequencies K (OpenCL runs)")
    ap.add_argument("--pixels", type=int, default=256, help="pixels for probe_pixels")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--device", default=None, help="OpenCL device setting (else the env var)")
    args = ap.parse_args(argv)

    import fluxprobe.probing.opencl as ocl

    rng = np.random.default_rng(2024)
    m, k = args.ticks, args.freqs
    ticks = np.sort(rng.integers(0, 3_600 * 10**12, m))  # an hour at 1 ps
    start, step = int(rng.integers(0, 2**62)) << 66, int(rng.integers(1, 2**40)) << 64
    hi, lo = grid_words(start, step, k)
    ref64 = reference(ticks, hi[:64], lo[:64], 1.0)
    noise = np.sqrt(m)
    per_pix = max(1, m // args.pixels)
    offsets = np.arange(args.pixels + 1, dtype=np.int64) * per_pix
    pticks = ticks[: offsets[-1]]
    pref = np.stack([reference(pticks[offsets[p] : offsets[p + 1]], hi[:64], lo[:64], 1.0)
                     for p in range(args.pixels)])  # fmt: skip

    rows = []
    mr, kr = min(m, 4096), min(k, 256)
    t = _median_s(lambda: reference(ticks[:mr], hi[:kr], lo[:kr], 1.0), args.repeats)
    rows.append(("numpy reference", "probe_words", "float64", mr, kr, t / (mr * kr), 0.0))

    status = ocl.available(args.device)
    device = status.device if status else f"none ({status.reason})"
    if status:
        eng = ocl.OpenCLEngine(args.device)
        for prec in ocl.PRECISIONS:
            calls = {
                "probe_words": (lambda p=prec: eng.probe_words(ticks, hi, lo, 1.0, precision=p),
                                m * k),
                "probe_grid": (lambda p=prec: eng.probe_grid(ticks, start, step, k, 1.0,
                                                             precision=p), m * k),
                "probe_pixels": (lambda p=prec: eng.probe_pixels(pticks, offsets, 1.0, hi, lo,
                                                                 precision=p),
                                 pticks.size * k),
            }  # fmt: skip
            for name, (fn, elements) in calls.items():
                out = fn()  # warm-up: builds the program
                if name == "probe_pixels":
                    err = np.max(np.abs(out[:, :64] - pref)) / np.sqrt(per_pix)
                    shape = (f"{args.pixels}×{per_pix}", k)
                else:
                    err = np.max(np.abs(out[:64] - ref64)) / noise
                    shape = (m, k)
                t = _median_s(fn, args.repeats)
                rows.append((f"OpenCL {eng.describe()['device_type']}", name, prec, *shape,
                             t / elements, err))  # fmt: skip

    print("## Direct-sum probing, ns per (frequency × timestamp) element\n")
    print(f"- machine: {_machine()}")
    print(f"- OpenCL device: {device}")
    print(f"- commit: {_commit()}")
    print(f"- medians of {args.repeats} runs; error = max |Δp| vs numpy reference / (√M/W)\n")
    print("| engine | call | precision | M | K | ns/element | error / noise |")
    print("|---|---|---|---|---|---|---|")
    for eng_name, call, prec, mm, kk, sec, err in rows:
        print(f"| {eng_name} | {call} | {prec} | {mm} | {kk} | {sec * 1e9:.2f} | {err:.1e} |")


if __name__ == "__main__":
    main()
