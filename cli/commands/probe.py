"""``fluxprobe probe``: scan, detect and reconstruct (or probe known frequencies)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from fluxprobe.errors import InputError

from ..report import component_table
from ._common import Progress, load_stream, write_json
from ._common import read_frequencies as read

if TYPE_CHECKING:
    import numpy as np

    from fluxprobe.probing.pipeline import ProbeRequest
    from fluxprobe.probing.stream import Stream

from ._common import (
    DEFAULT_CAP,
    HelpText,
    exact_seconds,
    help_fields,
    positive_float,
    seconds_float,
    si_float,
)


def _default_chunk() -> str:
    from fluxprobe.probing.stream import DEFAULT_CHUNK_PHOTONS  # deferred: fast CLI startup

    return f"{DEFAULT_CHUNK_PHOTONS:,}"


def _chunk_photons(args: argparse.Namespace) -> int | None:
    from fluxprobe.probing.stream import MIN_CHUNK_PHOTONS  # deferred: fast CLI startup

    n = args.chunk_photons
    if n is None:
        return None
    if n != int(n) or n < MIN_CHUNK_PHOTONS:
        raise InputError(f"--chunk-photons must be a whole number of at least {MIN_CHUNK_PHOTONS}")
    return int(n)


CHANNEL_HELP = (
    "keep one detector channel; numbers as ptufile gives them, 0-based: the PicoHarp 300 "
    "T2 record channel (0 = its sync input, 1-4 the detectors), the PicoHarp 300 T3 routing "
    "channel minus one (PT3 'ch1' is 0), the HydraHarp/MultiHarp/TimeHarp input from 0. "
    "Default: all detector channels merged (said on stderr); RESULT.json lists them"
)


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """The ``probe`` subcommand's options.

    Long by design: one argparse declaration per option, with its help text; splitting it
    would scatter the command's interface over several functions.
    """
    p = sub.add_parser(
        "probe",
        help="reconstruct a flux function from a timestamp stream",
        description="Scan frequency bands with CFAR detection and write the flux function "
        "dc + sum(amplitude*cos(2*pi*frequency*t + phase)) as RESULT.json; or, with "
        "--frequencies, probe exactly the given frequencies.",
    )
    p.add_argument("stream", help=".npy ticks, a PicoQuant .ptu/.pt2/.pt3 file, or a store")
    p.add_argument(
        "--resolution",
        type=exact_seconds,
        default=None,
        metavar="SECONDS",
        help="tick length, read exactly from its text: a decimal (4e-12) or a fraction "
        "(1/256e9); required for .npy unless its .json sidecar has it",
    )
    p.add_argument(
        "--exposure",
        type=exact_seconds,
        default=None,
        metavar="SECONDS",
        help="exposure, exact like --resolution (default: PicoQuant files the time the "
        "measurement ran, TTResult_StopAfter checked against the records; .npy the sidecar "
        "or (last tick + 1) x resolution)",
    )
    p.add_argument(
        "--band",
        action="append",
        default=[],
        metavar="FMIN:FMAX[:STEP][@WINDOW]",
        help="band to scan (repeatable); STEP defaults to 0.6/WINDOW (1/WINDOW "
        "next to DC), WINDOW to the exposure",
    )
    p.add_argument(
        "--fmax",
        type=positive_float,
        default=None,
        metavar="HZ",
        help="no bands: plan adaptively up to HZ (coarse pass, refinement where "
        "energy is, comb completion); add --exhaustive to scan 0:HZ instead",
    )
    p.add_argument(
        "--exhaustive", action="store_true", help="with --fmax: scan every frequency up to it"
    )
    p.add_argument(
        "--frequencies",
        metavar="FILE|F,F,...",
        help="text file of frequencies (Hz), one per line, or a comma list: probe exactly "
        "those (0 Hz is the dc term, reported as dc)",
    )
    p.add_argument(
        "--alpha",
        type=si_float,
        default=None,
        help="CFAR false-alarm probability per frequency (default 1/#freqs per band)",
    )
    p.add_argument("--output", "-o", required=True, metavar="RESULT.json")
    p.add_argument("--channel", type=int, default=None, metavar="N", help=CHANNEL_HELP)
    p.add_argument("--pixel", type=int, default=None, help="pixel index (scan stores)")
    cap = p.add_argument(
        "--max-frequencies",
        type=si_float,
        default=None,
        metavar="N",
        help="refuse plans with more frequencies than N, all pixels together (default "
        "%(cap)s, the daemon's default; an exhaustive room-scale scan needs 6e10)",
    )
    help_fields(cap, cap=DEFAULT_CAP)
    p.add_argument(
        "--eps", type=positive_float, default=1e-9, help="NUFFT tolerance (default 1e-9)"
    )
    p.add_argument(
        "--precision",
        choices=["float64", "float32"],
        default="float32",
        help="detection pass of the band scans: float32 (default) is the single-precision "
        "tier (candidates near the threshold re-tested in double: the same detections); "
        "float64 computes every sub-band in double",
    )
    p.add_argument(
        "--engine",
        choices=["auto", "direct", "nufft", "opencl"],
        default="auto",
        help="probing engine (default auto: by problem size and devices)",
    )
    p.add_argument(
        "--scheduler",
        default=None,
        metavar="threads|local|tcp://HOST:PORT",
        help="where band chunks run: threads in this process (default), an "
        "in-process Dask LocalCluster, or an existing Dask scheduler",
    )
    p.add_argument("--workers", type=int, default=None, help="threads (default: one per core)")
    chunk = p.add_argument(
        "--chunk-photons",
        type=si_float,
        default=None,
        metavar="N",
        help="photons read and processed at a time (default %(chunk)s): a longer stream "
        "(.npy memory-mapped, a store) is probed chunk by chunk in memory bounded by N, "
        "about 120 bytes per photon per worker",
    )
    help_fields(chunk, chunk=HelpText(_default_chunk))
    p.add_argument(
        "--dead-time",
        type=seconds_float,
        default=None,
        metavar="SECONDS",
        help="compensate a non-paralyzable dead time (Algorithm 1, Eq. 85): "
        "dc and amplitudes then describe the incident flux",
    )
    p.add_argument(
        "--allow-aliasing",
        action="store_true",
        help="permit frequencies above 1/(2Q) (Proposition 2)",
    )
    p.add_argument(
        "--plot",
        metavar="FILE.png",
        default=None,
        help="write the spectrum: measured |2p_f| envelope, CFAR threshold and components",
    )
    p.add_argument(
        "--quiet", "-q", action="store_true", help="no progress bar, no table of components"
    )
    p.set_defaults(func=run)


def read_frequencies(text: str) -> np.ndarray:
    """``--frequencies``: a text file of frequencies (Hz) or a comma list (see
    :func:`._common.read_frequencies`)."""
    return read(text)


def _warn(result: dict) -> None:
    """The result's warnings on stderr, one line each (a scan: one line for all pixels)."""
    if "results" in result:
        plans = [r.get("adaptive", {}) for r in result["results"]]
        plans = [a for a in plans if "fraction_skipped" in a]
        if plans:
            sk = sorted(a["fraction_skipped"] for a in plans)
            mb = sorted(a["missed_below_amplitude"] for a in plans)
            sys.stderr.write(
                f"fluxprobe: adaptive plans of {len(plans)} pixels: skipped "
                f"{100 * sk[0]:.1f}–{100 * sk[-1]:.1f}% of the band; there lines below "
                f"{mb[0]:.3g}–{mb[-1]:.3g} photons/s may be missed "
                f"({100 * plans[0]['missed_detection_probability']:.0f}% are found above)\n"
            )
        warned = [i for i, r in zip(result["pixels"], result["results"]) if r.get("warnings")]
        if warned:
            first = result["results"][result["pixels"].index(warned[0])]["warnings"][0]
            sys.stderr.write(
                f"fluxprobe: warning: {len(warned)} of {len(result['pixels'])} pixels "
                f"(first {warned[0]}: {first})\n"
            )
        return
    for line in result.get("warnings", []):
        sys.stderr.write(f"fluxprobe: warning: {line}\n")
    summary = (result.get("adaptive") or {}).get("summary")
    if summary:  # what an adaptive plan left out (probing.adaptive.summary_line)
        sys.stderr.write(f"fluxprobe: adaptive plan: {summary}\n")


def run(args: argparse.Namespace) -> int:
    from fluxprobe.probing.pipeline import run_probe  # deferred: fast CLI startup

    # deferred: fast CLI startup
    from fluxprobe.storage.pipeline import DEFAULT_MAX_FREQUENCIES

    limit = DEFAULT_MAX_FREQUENCIES if args.max_frequencies is None else args.max_frequencies
    request = _request(args, limit)
    limit = request.max_frequencies or limit  # validated (a whole number ≥ 1)
    chunk_photons = _chunk_photons(args)
    # a store as it is: the function the daemon's jobs call (every pixel of a scan unless
    # --pixel); files, or a store with a tick/exposure override: one stream
    as_dataset = Path(args.stream).is_dir() and args.resolution is None and args.exposure is None
    stream = None if as_dataset else _checked_stream(args, request, limit, chunk_photons)
    executor = None
    if request.mode != "frequencies":
        from fluxprobe.probing.parallel import make_executor  # deferred: fast CLI startup

        executor = make_executor(args.scheduler, workers=args.workers)
    is_scan = False
    if as_dataset:
        from fluxprobe.storage import store_kind  # deferred: fast CLI startup

        is_scan = store_kind(args.stream) == "fluxprobe-scan"
    whole_scan = is_scan and args.pixel is None
    if args.plot and whole_scan:
        raise InputError("--plot draws one stream's spectrum: give --pixel N for a scan")
    # a scan counts progress in pixels (no frequency rate to show)
    per_freq = not is_scan and request.mode != "adaptive"  # adaptive: stages, not freqs
    bar = Progress(
        "probe", enabled=False if args.quiet else None, unit="freq" if per_freq else None
    )
    try:
        if as_dataset:
            # deferred: fast CLI startup
            from fluxprobe.storage.pipeline import Selection, probe_dataset

            res = probe_dataset(
                args.stream,
                request,
                Selection(
                    pixels=None if args.pixel is None else [args.pixel],
                    channel=args.channel,
                    chunk_photons=chunk_photons,
                ),
                executor=executor,
                progress=bar,
                max_frequencies=limit,
            )
            result = res.answer if whole_scan else res.results[0]
        else:
            assert stream is not None  # loaded above: not a dataset
            result = run_probe(stream, request, executor=executor, progress=bar)
    finally:
        bar.close()
        if executor is not None:
            executor.close()
    result["input"] = str(args.stream)
    write_json(args.output, result)
    _warn(result)
    _note_sharp_below_zero(result)
    if args.plot:
        from ..plots import plot_result_spectrum  # deferred: fast CLI startup

        plot_result_spectrum(result, args.plot)
    if not args.quiet:
        _say_done(result, args)
    return 0


def _checked_stream(
    args: argparse.Namespace, request: ProbeRequest, limit: int, chunk_photons: int | None
) -> Stream:
    """The one stream of a file (or of a store with a tick/exposure override), its work
    checked against ``limit`` before any transform."""
    from fluxprobe.storage.pipeline import check_work  # deferred: fast CLI startup

    stream = load_stream(
        args.stream,
        resolution_s=args.resolution,
        exposure_s=args.exposure,
        channel=args.channel,
        pixel=args.pixel,
        chunk_photons=chunk_photons,
    )
    check_work(
        request,
        stream.resolution_s,
        stream.exposure_s,
        limit=limit,
        exposure_source=stream.exposure_source,
    )
    return stream


def _request(args: argparse.Namespace, limit: int) -> ProbeRequest:
    """The :class:`probing.pipeline.ProbeRequest` of the command line (the daemon's probe
    job builds the same one from its body)."""
    from fluxprobe.probing.pipeline import ProbeRequest  # deferred: fast CLI startup

    return ProbeRequest.build(
        names="cli",
        bands=args.band or None,
        fmax_hz=args.fmax,
        exhaustive=args.exhaustive,
        frequencies_hz=read_frequencies(args.frequencies) if args.frequencies else None,
        alpha=args.alpha,
        dead_time_s=args.dead_time,
        eps=args.eps,
        engine=args.engine,
        precision=args.precision,
        max_frequencies=limit,
        allow_aliasing=args.allow_aliasing,
    )


def _note_sharp_below_zero(result: dict) -> None:
    """One line on stderr where the sharp flux goes below zero beyond its noise at one of
    the result's shown timescales (what is shown is the non-negative flux)."""
    below = [
        ts
        for ts in (result.get("display") or {}).get("timescales") or []
        if ts.get("sharp_below_noise")
    ]
    if below:
        worst = min(below, key=lambda ts: ts["sharp_min_over_dc"])
        print(
            f"note: the sharp flux (the components' plain sum) goes to "
            f"{worst['sharp_min_over_dc']:+.3g}·dc at the {worst['window']:.3g} s timescale, "
            "below zero beyond its noise; what is shown (plot, render, evaluate) is the flux "
            "under non-negative kernels (RESULT.json display)",
            file=sys.stderr,
        )


def _say_done(result: dict, args: argparse.Namespace) -> None:
    """The component table (one stream) or the pixel count (a scan), and where it went."""
    if "results" in result:
        n = sum(len(r["components"]) for r in result["results"])
        print(f"{len(result['results'])} pixels, {n} components -> {args.output}")
    else:
        print(component_table(result))
        print(
            f"{len(result['components'])} components, dc {result['dc']:.6g} photons/s, "
            f"{result.get('runtime_seconds', 0.0):.2f} s -> {args.output}"
            + (f", {args.plot}" if args.plot else "")
        )
