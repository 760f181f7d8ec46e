"""How time and peak memory of ``fluxprobe probe`` grow with photons and with frequencies.

Streams are synthetic and written chunk by chunk, never held in memory whole: a flux
``dc·(1 + 0.3 cos 2π·50 Hz·t + 0.1 cos(2π·123.4 Hz·t + 1))`` sampled as a Poisson process
(exponential gaps in integer 4 ps ticks, thinned by the modulation), into a ``.npy`` (its
header, then the ticks appended) or an acquisition store (:class:`AcquisitionWriter`,
flushed after each chunk).  Each probe runs as its own ``fluxprobe probe`` process; its
peak resident set is the kernel's ``ru_maxrss`` of that child (``os.wait4``), its time the
wall clock around it.

Two sweeps, each fitted with a power law ``time ∝ x^k`` (least squares in log–log):

* photons (10⁶ … 10⁹) on a fixed plan: 100 s exposure, ``--band 0:200`` (33,433
  frequencies), rate 10⁴ … 10⁷ /s; the largest point is an acquisition store;
* frequencies (10⁶ … 10¹⁰) on a fixed stream of 10⁴ photons over 1 s:
  ``--band 100:F`` with F = 0.6·K Hz (the default 0.6/W step).

Usage::

    .venv/bin/python benchmarks/stream_scale.py write-npy OUT.npy --photons 3e8 --rate 1e6
    .venv/bin/python benchmarks/stream_scale.py write-store OUT.zarr --photons 1e9 --rate 1e6
    .venv/bin/python benchmarks/stream_scale.py sweep --dir /work/tmp-streams \\
        --photons 1e6,1e7,1e8,1e9 --frequencies 1e6,1e7,1e8,1e9,1e10 \\
        --out docs/bench/stream-scale.json --plot docs/bench/stream-scale.png

``sweep`` deletes each stream after probing it (1e9 ticks are 8 GB).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

Q = 4e-12  # tick (s)
TONES = ((50.0, 0.3, 0.0), (123.4, 0.1, 1.0))  # (Hz, relative amplitude, phase)
CHUNK = 1 << 22  # photons generated at a time


def _chunks(n: int, rate: float, seed: int):
    """Sorted int64 ticks of ``n`` photons of the module's flux, ``CHUNK`` at a time."""
    rng = np.random.default_rng(seed)
    peak = rate * (1.0 + sum(a for _, a, _ in TONES))
    mean_gap = 1.0 / (peak * Q)  # ticks
    last = 0
    left = n
    while left > 0:
        m = int(min(CHUNK, left) / (rate / peak) * 1.05) + 64
        gaps = np.floor(rng.exponential(mean_gap, m)).astype(np.int64) + 1
        t = last + np.cumsum(gaps)
        s = t * Q
        phi = np.ones(m)
        for f, a, p in TONES:
            phi += a * np.cos(2 * np.pi * f * s + p)
        keep = rng.random(m) * peak < rate * phi
        t = t[keep][:left]
        last = int(t[-1])
        left -= t.size
        yield t


def write_npy(path: Path, n: int, rate: float, seed: int = 1) -> float:
    """Write the ticks to ``path`` chunk by chunk; return the exposure (s)."""
    n = int(n)
    with open(path, "wb") as fh:
        np.lib.format.write_array_header_1_0(
            fh, {"descr": "<i8", "fortran_order": False, "shape": (n,)}
        )
        last = 0
        for t in _chunks(n, rate, seed):
            fh.write(t.astype("<i8").tobytes())
            last = int(t[-1])
    exposure = _exposure(last, n, rate)
    path.with_suffix(".json").write_text(json.dumps({"resolution_s": Q, "exposure_s": exposure}))
    return exposure


def _exposure(last: int, n: int, rate: float) -> float:
    return math.ceil((last + 1) * Q * 1e6) / 1e6  # to the next µs after the last photon


def write_store(path: Path, n: int, rate: float, seed: int = 1) -> float:
    """Write an acquisition store chunk by chunk (flushed after each); return W (s)."""
    from fluxprobe.storage.acquisition import AcquisitionWriter

    n = int(n)
    w = AcquisitionWriter(
        path,
        Q,
        metadata={"scene": {"synthetic": "stream_scale"}},
        chunk_records=1 << 20,
        durable=False,
        flush_interval_s=3600,
    )
    last = 0
    with w:
        for t in _chunks(n, rate, seed):
            w.append(t, np.ones(t.size, np.uint8))
            w.flush()
            last = int(t[-1])
        exposure = _exposure(last, n, rate)
        w.set_exposure(math.ceil(exposure / Q))
    return exposure


def _du(path: Path) -> int:
    if path.is_file():
        return path.stat().st_size
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def run_probe(stream: Path, band: str, out: Path, extra: list[str] | None = None) -> dict:
    """One ``fluxprobe probe`` child: wall seconds and its peak RSS (bytes)."""
    cmd = [
        sys.executable,
        "-m",
        "fluxprobe.cli",
        "probe",
        str(stream),
        "--band",
        band,
        "-o",
        str(out),
        "-q",
        "--max-frequencies",
        "2e10",
        *(extra or []),
    ]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    err = proc.stderr.read().decode(errors="replace")
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode:
        raise SystemExit(f"probe failed ({proc.returncode}): {' '.join(cmd)}\n{err[-2000:]}")
    res = json.loads(out.read_text())
    return {
        "seconds": wall,
        "cpu_seconds": usage.ru_utime + usage.ru_stime,
        "peak_rss_bytes": int(usage.ru_maxrss) * 1024,
        "n_timestamps": res["n_timestamps"],
        "n_frequencies": sum(b["n_frequencies"] for b in res["bands"]),
        "components": [
            (round(c["frequency"], 4), round(c["amplitude"], 2))
            for c in sorted(res["components"], key=lambda c: -c["amplitude"])[:3]
        ],
    }


def _cpu(r: dict) -> float:
    """CPU seconds (user + system) of a probe: on a shared machine its wall time measures
    the other sessions too."""
    return r.get("cpu_seconds", r["seconds"])


def fit_exponent(x, y) -> float:
    """k of ``y ∝ x^k`` (least squares in log–log)."""
    return float(np.polyfit(np.log(np.asarray(x, float)), np.log(np.asarray(y, float)), 1)[0])


def sweep(args) -> dict:
    work = Path(args.dir)
    work.mkdir(parents=True, exist_ok=True)
    rows_p, rows_f = [], []
    for n in [float(v) for v in args.photons.split(",") if v]:
        rate = n / 100.0
        store = n >= args.store_from
        path = work / (f"p{n:.0e}.zarr" if store else f"p{n:.0e}.npy")
        t0 = time.perf_counter()
        (write_store if store else write_npy)(path, int(n), rate, seed=2)
        t_write = time.perf_counter() - t0
        size = _du(path)
        r = run_probe(path, "0:200", work / "r.json")
        r.update(
            photons=int(n),
            input="zarr store" if store else "npy (memory-mapped)",
            bytes_on_disk=size,
            write_seconds=t_write,
        )
        print(json.dumps(r), flush=True)
        rows_p.append(r)
        shutil.rmtree(path) if path.is_dir() else path.unlink()
        path.with_suffix(".json").unlink(missing_ok=True)
    if args.frequencies:
        path = work / "f.npy"
        write_npy(path, 10_000, 1e4, seed=3)
        for k in [float(v) for v in args.frequencies.split(",") if v]:
            r = run_probe(path, f"100:{0.6 * k:.6g}", work / "r.json")
            r.update(frequencies_requested=k)
            print(json.dumps(r), flush=True)
            rows_f.append(r)
        path.unlink()
        path.with_suffix(".json").unlink(missing_ok=True)
    commit = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    out = {
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python "
        f"{platform.python_version()}, shared with other sessions",
        "commit": commit,
        "chunk_photons": "default",
        "photons": rows_p,
        "frequencies": rows_f,
    }
    out["startup_cpu_seconds"] = startup_cpu(work)
    add_exponents(out)
    return out


def startup_cpu(work: Path) -> float:
    """CPU seconds of a probe of 1000 photons (``--band 0:10``): the interpreter's start
    and imports, subtracted before the exponents are fitted."""
    path = work / "startup.npy"
    write_npy(path, 1000, 1000.0, seed=9)
    r = run_probe(path, "0:10", work / "r.json")
    path.unlink()
    path.with_suffix(".json").unlink(missing_ok=True)
    return r["cpu_seconds"]


def add_exponents(res: dict) -> dict:
    """The fitted exponents of CPU time (less the start-up, ``startup_cpu_seconds``) and
    of peak RSS against photons and frequencies."""
    t0 = res.get("startup_cpu_seconds", 0.0)
    for key, x in (("photons", "photons"), ("frequencies", "n_frequencies")):
        rows = res.get(key) or []
        if len(rows) > 1:
            xs = [r[x] for r in rows]
            ys = [max(_cpu(r) - t0, 1e-3) for r in rows]
            res[f"{key}_time_exponent"] = fit_exponent(xs, ys)
            big = [(a, b) for a, b in zip(xs, ys) if b >= 2.0]  # work ≫ fixed costs
            if len(big) > 1:
                res[f"{key}_time_exponent_large"] = fit_exponent(*zip(*big))
            res[f"{key}_rss_exponent"] = fit_exponent(xs, [r["peak_rss_bytes"] for r in rows])
    return res


def report(res: dict) -> str:
    lines = [
        f"Machine: {res['machine']}; commit {res['commit']}; one run per point. CPU time is "
        "user + system of the probe process (its wall time measures the other sessions "
        f"too); exponents are fitted to CPU time less the start-up "
        f"({res.get('startup_cpu_seconds', 0.0):.1f} s, a probe of 1000 photons).",
        "",
    ]
    if res["photons"]:
        lines += [
            "Photons (100 s exposure, `--band 0:200`):",
            "",
            "| photons | input | CPU s | wall s | peak RSS | on disk |",
            "|---|---|---|---|---|---|",
        ]
        lines += [
            f"| {r['photons']:.0e} | {r['input']} | {_cpu(r):.1f} | {r['seconds']:.1f} | "
            f"{r['peak_rss_bytes'] / 1e9:.2f} GB | {r['bytes_on_disk'] / 1e9:.2f} GB |"
            for r in res["photons"]
        ]
        if "photons_time_exponent" in res:
            lines += [
                "",
                f"CPU time ∝ photons^{res['photons_time_exponent']:.2f} (all points; "
                f"{res.get('photons_time_exponent_large', float('nan')):.2f} over those "
                f"with ≥ 2 s of work), peak RSS ∝ photons^{res['photons_rss_exponent']:.2f}",
            ]
    if res["frequencies"]:
        lines += [
            "",
            "Frequencies (10⁴ photons over 1 s, `--band 100:F`):",
            "",
            "| frequencies | CPU s | wall s | peak RSS |",
            "|---|---|---|---|",
        ]
        lines += [
            f"| {r['n_frequencies']:.3g} | {_cpu(r):.1f} | {r['seconds']:.1f} | "
            f"{r['peak_rss_bytes'] / 1e9:.2f} GB |"
            for r in res["frequencies"]
        ]
        if "frequencies_time_exponent" in res:
            lines += [
                "",
                f"CPU time ∝ frequencies^{res['frequencies_time_exponent']:.2f} (all points; "
                f"{res.get('frequencies_time_exponent_large', float('nan')):.2f} over those "
                f"with ≥ 2 s of work), peak RSS ∝ "
                f"frequencies^{res['frequencies_rss_exponent']:.2f}",
            ]
    return "\n".join(lines) + "\n"


def plot(res: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, key, xkey, label in (
        (axes[0], "photons", "photons", "photons (100 s, --band 0:200)"),
        (axes[1], "frequencies", "n_frequencies", "frequencies (10⁴ photons, 1 s)"),
    ):
        rows = res[key]
        if not rows:
            ax.set_visible(False)
            continue
        x = np.array([r[xkey] for r in rows], float)
        t = np.array([_cpu(r) for r in rows])
        m = np.array([r["peak_rss_bytes"] for r in rows]) / 1e9
        ax.loglog(x, t, "o-", color="C0", label="CPU time (s)")
        ax.set_xlabel(label)
        ax.set_ylabel("CPU time, user + system (s)", color="C0")
        k = res.get(f"{key}_time_exponent")
        k2 = res.get(f"{key}_time_exponent_large")
        if k is not None:
            tail = f" ({k2:.2f} where work ≥ 2 s)" if k2 is not None else ""
            ax.set_title(f"CPU time ∝ {key}^{k:.2f}{tail}", fontsize=10)
        ax2 = ax.twinx()
        ax2.semilogx(x, m, "s--", color="C3", label="peak RSS (GB)")
        ax2.set_ylabel("peak RSS (GB)", color="C3")
        ax2.set_ylim(0, max(4.0, 1.1 * m.max()))
        ax.grid(True, which="both", alpha=0.3)
    fig.suptitle(f"fluxprobe probe: {res['machine']}, commit {res['commit']}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    for name in ("write-npy", "write-store"):
        p = sub.add_parser(name)
        p.add_argument("path")
        p.add_argument("--photons", type=float, required=True)
        p.add_argument("--rate", type=float, default=1e6)
        p.add_argument("--seed", type=int, default=1)
    p = sub.add_parser("sweep")
    p.add_argument("--dir", required=True)
    p.add_argument("--photons", default="1e6,1e7,1e8,1e9")
    p.add_argument("--frequencies", default="1e6,1e7,1e8,1e9,1e10")
    p.add_argument(
        "--store-from",
        type=float,
        default=1e9,
        help="photon counts from this on are written as an acquisition store",
    )
    p.add_argument("--out", default=None)
    p.add_argument("--plot", default=None)
    p = sub.add_parser("combine", help="one report and plot from sweeps run apart")
    p.add_argument("inputs", nargs="+")
    p.add_argument("--out", required=True)
    p.add_argument("--plot", default=None)
    args = ap.parse_args(argv)
    if args.cmd == "combine":
        res: dict = {}
        for name in args.inputs:
            part = json.loads(Path(name).read_text())
            for k, v in part.items():
                if isinstance(v, list):
                    res[k] = res.get(k, []) + v
                elif v is not None and k not in res:
                    res[k] = v
        if "startup_cpu_seconds" not in res:
            import tempfile

            with tempfile.TemporaryDirectory() as tmp:
                res["startup_cpu_seconds"] = startup_cpu(Path(tmp))
        add_exponents(res)
        Path(args.out).write_text(json.dumps(res, indent=1) + "\n")
        Path(args.out).with_suffix(".md").write_text(report(res))
        if args.plot:
            plot(res, args.plot)
        print(report(res))
        return 0
    if args.cmd in ("write-npy", "write-store"):
        t0 = time.perf_counter()
        fn = write_npy if args.cmd == "write-npy" else write_store
        w = fn(Path(args.path), int(args.photons), args.rate, args.seed)
        print(
            f"{args.path}: {int(args.photons):,} photons, exposure {w} s, "
            f"{time.perf_counter() - t0:.1f} s"
        )
        return 0
    res = sweep(args)
    if args.out:
        Path(args.out).write_text(json.dumps(res, indent=1) + "\n")
        Path(args.out).with_suffix(".md").write_text(report(res))
    if args.plot:
        plot(res, args.plot)
    print(report(res))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
