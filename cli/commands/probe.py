"""``fluxprobe probe``: scan, detect and reconstruct (or probe known frequencies)."""

from __future__ import annotations

from ._common import exact_seconds, positive_float, seconds_float, si_float

CHANNEL_HELP = (
    "keep one detector channel; numbers as ptufile gives them, 0-based: the PicoHarp 300 "
    "T2 record channel (0 = its sync input, 1-4 the detectors), the PicoHarp 300 T3 routing "
    "channel minus one (PT3 'ch1' is 0), the HydraHarp/MultiHarp/TimeHarp input from 0. "
    "Default: all detector channels merged (said on stderr); RESULT.json lists them"
)


def register(sub) -> None:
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
        metavar="FILE",
        help="text file of frequencies (Hz), one per line: probe exactly those (0 Hz is "
        "the dc term, reported as dc)",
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
    p.add_argument(
        "--max-frequencies",
        type=si_float,
        default=None,
        help="refuse plans with more frequencies than this",
    )
    p.add_argument(
        "--eps", type=positive_float, default=1e-9, help="NUFFT tolerance (default 1e-9)"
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


def read_frequencies(path: str):
    import numpy as np

    from fluxprobe.errors import InputError

    try:
        text = open(path).read()
    except OSError as exc:
        raise InputError(f"cannot read frequencies file {path!r}: {exc.strerror}") from None
    vals = []
    for i, line in enumerate(text.splitlines(), 1):
        s = line.split("#", 1)[0].strip()
        if not s:
            continue
        try:
            vals.append(float(s))
        except ValueError:
            raise InputError(f"{path}:{i}: not a frequency: {s!r}") from None
    if not vals:
        raise InputError(f"{path}: no frequencies")
    return np.array(vals)


def run(args) -> int:
    from fluxprobe.errors import InputError
    from fluxprobe.probing.nufft import NufftSettings
    from fluxprobe.probing.plan import parse_band
    from fluxprobe.probing.scan import fluxrec, oracle_result

    from ._common import Progress, load_stream, write_json

    if not args.band and not args.frequencies and not args.fmax:
        raise InputError(
            "give at least one --band FMIN:FMAX[:STEP][@WINDOW], --fmax HZ or --frequencies"
        )
    if sum(map(bool, (args.band, args.frequencies, args.fmax))) > 1:
        raise InputError("--band, --fmax and --frequencies are exclusive")
    specs = [parse_band(b) for b in args.band]
    if args.fmax and args.exhaustive:
        specs = [parse_band(f"0:{args.fmax!r}")]
    stream = load_stream(
        args.stream,
        resolution_s=args.resolution,
        exposure_s=args.exposure,
        channel=args.channel,
        pixel=args.pixel,
    )
    if args.frequencies:
        result = oracle_result(
            stream,
            read_frequencies(args.frequencies),
            allow_aliasing=args.allow_aliasing,
            dead_time_s=args.dead_time,
        )
    else:
        from fluxprobe.probing.parallel import make_executor

        executor = make_executor(args.scheduler, workers=args.workers)
        bar = Progress("probe", enabled=False if args.quiet else None)
        try:
            if args.fmax and not args.exhaustive:
                from fluxprobe.probing.adaptive import adaptive_fluxrec

                if args.dead_time:
                    raise InputError("--dead-time needs explicit --band or --fmax --exhaustive")
                res = adaptive_fluxrec(
                    stream,
                    args.fmax,
                    alpha=args.alpha,
                    settings=NufftSettings(eps=args.eps),
                    executor=executor,
                    allow_aliasing=args.allow_aliasing,
                    progress=bar,
                )
            else:
                res = fluxrec(
                    stream,
                    specs,
                    alpha=args.alpha,
                    settings=NufftSettings(eps=args.eps),
                    engine=args.engine,
                    executor=executor,
                    allow_aliasing=args.allow_aliasing,
                    max_frequencies=int(args.max_frequencies) if args.max_frequencies else None,
                    progress=bar,
                    dead_time_s=args.dead_time,
                )
        finally:
            bar.close()
            executor.close()
        result = res.to_dict()
        if "adaptive" in res.engine:
            result["adaptive"] = res.engine["adaptive"]
    result["input"] = str(args.stream)
    write_json(args.output, result)
    if args.plot:
        from ..plots import plot_result_spectrum

        plot_result_spectrum(result, args.plot)
    if not args.quiet:
        from ..report import component_table

        print(component_table(result))
        print(
            f"{len(result['components'])} components, dc {result['dc']:.6g} photons/s, "
            f"{result['runtime_seconds']:.2f} s -> {args.output}"
            + (f", {args.plot}" if args.plot else "")
        )
    return 0
