"""``fluxprobe image SCAN -o IMAGE.zarr``: every pixel's flux on one common timeline.

A thin caller of :func:`fluxprobe.storage.imaging.image_scan`: the shared frequency set
comes from ``--frequencies``, from ``--fundamentals`` (expanded to their harmonics and
sums/differences, seed E.3.1) or from a scan of the ``--discovery-pixels`` brightest pixels
(``--fmax`` adaptive and/or ``--band`` exhaustive); the pixels are aligned from the scan's
sync and marker records (``--alignment none`` skips it) and probed at that set.
"""

from __future__ import annotations

import argparse

from ._common import DEFAULT_CAP, help_fields, positive_float, si_float


def _floats(text: str) -> list[float]:
    import argparse

    try:
        out = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        msg = f"expected comma-separated numbers, got {text!r}"
        raise argparse.ArgumentTypeError(msg) from None
    if not out:
        raise argparse.ArgumentTypeError("expected at least one number")
    return out


def _pixels(text: str) -> int | list[int]:
    import argparse

    try:
        if "," in text:
            return [int(v) for v in text.split(",")]
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected N or I,J,..., got {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError("--discovery-pixels must be ≥ 1")
    return n


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "image",
        help="probe every pixel of a scan at a shared frequency set into an image store",
        description="Turn a scan store into an image store (Zarr): shared frequencies, "
        "amplitude and phase per pixel relative to one common time origin, dc image.",
    )
    p.add_argument("scan", metavar="SCAN", help="scan store")
    p.add_argument("--output", "-o", required=True, metavar="IMAGE.zarr")
    g = p.add_argument_group("frequency set (one of)")
    g.add_argument("--frequencies", type=_floats, metavar="F1,F2,...", help="probe these (Hz)")
    g.add_argument(
        "--fundamentals", type=_floats, metavar="F1,F2", help="expand these fundamentals (Hz)"
    )
    g.add_argument("--fmax", type=positive_float, help="discover: adaptive scan up to FMAX Hz")
    g.add_argument(
        "--band", action="append", default=None, metavar="FMIN:FMAX[:STEP][@WINDOW]",
        help="discover: exhaustive band scan (repeatable)",
    )  # fmt: skip
    g.add_argument(
        "--discovery", choices=("pooled", "pixels"), default="pooled",
        help="with --fmax: pooled (default) finds the set from the whole scan (the slow "
        "band's power summed over pixels, the whole axis on the brightest); pixels scans "
        "the --discovery-pixels (always so with --band)",
    )  # fmt: skip
    g.add_argument(
        "--discovery-pixels", type=_pixels, default=1, metavar="N|I,J,...",
        help="the N brightest pixels (default 1) or these scan indices",
    )  # fmt: skip
    g.add_argument(
        "--refine-pixels", type=int, default=16, metavar="N",
        help="refine discovered fundamentals jointly over the pixels among the N brightest "
        "that see their comb (default 16; 0: the discovery pixel's values)",
    )  # fmt: skip
    p.add_argument(
        "--harmonic-max", type=_floats, default=None, metavar="H1,H2",
        help="harmonic limit per fundamental, fastest first (Hz; default 15e9,1e5)",
    )  # fmt: skip
    p.add_argument("--cross-orders", type=int, default=2, help="side lines per harmonic (2)")
    p.add_argument("--dead-time", type=positive_float, default=None, metavar="SECONDS")
    p.add_argument(
        "--alignment", choices=("auto", "device-clock", "none"), default="auto",
        help="auto: markers, else the TDC's free-running clock where the scan has it (default)",
    )  # fmt: skip
    p.add_argument("--sync-hz", type=si_float, default=None, help="sync frequency (Hz)")
    p.add_argument("--marker-mask", type=int, default=1, help="marker bits that anchor pulse 0")
    p.add_argument("--engine", choices=("lattice", "direct", "opencl"), default="lattice")
    p.add_argument("--workers", type=int, default=1, help="threads probing the pixels (1)")
    cap = p.add_argument(
        "--max-frequencies",
        type=si_float,
        default=None,
        metavar="N",
        help="refuse a discovery scan plus --frequencies x pixels of more than N "
        "frequencies (default %(cap)s)",
    )
    help_fields(cap, cap=DEFAULT_CAP)
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


def check_image_work(args: argparse.Namespace) -> dict:
    """The frequencies ``image`` will probe — the discovery scans (per discovery pixel, the
    estimator of ``probe`` and the daemon's jobs) plus ``--frequencies`` on every pixel —
    refused beyond ``--max-frequencies`` (default
    :data:`storage.pipeline.DEFAULT_MAX_FREQUENCIES`) with the estimate."""
    from fluxprobe.errors import InputError, LimitExceeded
    from fluxprobe.probing.pipeline import ProbeRequest
    from fluxprobe.storage.pipeline import DEFAULT_MAX_FREQUENCIES, check_work
    from fluxprobe.storage.scan import ScanReader

    limit = args.max_frequencies or DEFAULT_MAX_FREQUENCIES
    if not (limit >= 1):
        raise InputError("--max-frequencies must be a positive whole number")
    scan = ScanReader(args.scan)
    q, w = scan.resolution_s, scan.dwell_ticks * scan.resolution_s
    dp = args.discovery_pixels
    n_disc = min(dp if isinstance(dp, int) else len(dp), scan.n_pixels)
    n = len(args.frequencies) * scan.n_pixels if args.frequencies else 0
    pooled = args.fmax is not None and not args.band and args.discovery == "pooled"
    if pooled:  # the slow band on ≤ 1024 pixels, the coarse axis on 2 (discover_set)
        from fluxprobe.probing.imaging.discover import COARSE_BINS

        n += 2 * COARSE_BINS + min(scan.n_pixels, 1024) * int(2 * 2e4 * w + 2)
    plans = [{"fmax_hz": args.fmax}] if args.fmax is not None and not pooled else []
    plans += [{"bands": args.band}] if args.band else []
    for plan in plans:
        req = ProbeRequest.build(names="cli", **plan)
        est = check_work(req, q, w, limit=float("inf"), n_streams=n_disc)
        n += est["n_frequencies"]
    if n > limit:
        raise LimitExceeded(
            f"the image needs {n:.3g} frequencies ({n_disc} discovery pixel(s) of "
            f"{w:.6g} s dwell, {scan.n_pixels} pixels), more than the limit of {limit:.3g}; "
            f"raise it with --max-frequencies {n:.3g}",
            estimate={"n_frequencies": int(n)},
        )
    return {"n_frequencies": int(n)}


def run(args: argparse.Namespace) -> int:
    import json

    from fluxprobe.errors import InputError
    from fluxprobe.probing.plan import parse_band
    from fluxprobe.storage.imaging import ImagePlan, image_scan

    given = [args.frequencies is not None, args.fundamentals is not None]
    if sum(given) > 1:
        raise InputError("give only one of --frequencies and --fundamentals")
    if not any(given) and args.fmax is None and not args.band:
        raise InputError("give --frequencies, --fundamentals, --fmax or --band")
    if args.workers < 1:
        raise InputError("--workers must be ≥ 1")
    if args.cross_orders < 0:
        raise InputError("--cross-orders must be ≥ 0")
    if args.refine_pixels < 0:
        raise InputError("--refine-pixels must be ≥ 0")
    bands = [parse_band(b) for b in args.band] if args.band else None
    check_image_work(args)
    plan = ImagePlan(
        frequencies=args.frequencies,
        fundamentals=args.fundamentals,
        discovery_pixels=args.discovery_pixels,
        discovery=args.discovery,
        refine_pixels=args.refine_pixels,
        fmax_hz=args.fmax,
        bands=bands,
        harmonic_max_hz=args.harmonic_max,
        cross_orders=args.cross_orders,
        dead_time_s=args.dead_time,
        alignment=args.alignment,
        sync_hz=args.sync_hz,
        marker_mask=args.marker_mask,
        engine=args.engine,
        workers=args.workers,
    )
    summary = image_scan(args.scan, args.output, plan, overwrite=args.overwrite)
    if args.json:
        print(json.dumps(summary, indent=1))
    else:
        al = summary["alignment"]
        s = summary["seconds"]
        print(
            f"{args.output}: {summary['nx']}x{summary['ny']} pixels, "
            f"{summary['n_frequencies']} frequencies (fundamentals "
            f"{', '.join(f'{f:.9g} Hz' for f in summary['fundamentals_hz']) or 'none'}), "
            f"alignment {al['method']}, {s['total']:.1f} s (probing {s['probe']:.1f} s)"
        )
        for note in al["notes"]:
            print(f"  note: {note}")
    return 0
