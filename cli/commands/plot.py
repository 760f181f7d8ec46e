"""``fluxprobe plot``: draw a saved RESULT.json (spectrum and flux at four timescales)."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "plot",
        help="draw a saved RESULT.json: spectrum and flux at four timescales",
        description="Draw a RESULT.json written by 'fluxprobe probe' as one PNG: each band's "
        "measured |2p_f| envelope with its CFAR threshold and components, above the "
        "reconstructed flux at four timescales (the exposure down to four periods of the "
        "fastest component).",
    )
    p.add_argument("result", metavar="RESULT.json", help="a result of fluxprobe probe")
    p.add_argument("--output", "-o", required=True, metavar="FILE.png")
    p.add_argument(
        "--spectrum-only", action="store_true", help="draw the spectrum only (as probe --plot)"
    )
    p.add_argument(
        "--sharp",
        action="store_true",
        help="draw the plain sum of the components, low-passed by a brick wall (may ring "
        "below zero), instead of the flux under non-negative kernels",
    )
    p.set_defaults(func=run)


def read_result(path: str) -> dict:
    """A RESULT.json as a dict; InputError (one line) for anything else."""
    import json

    from fluxprobe.errors import InputError

    try:
        text = open(path).read()
    except OSError as exc:
        raise InputError(f"cannot read {path!r}: {exc.strerror}") from None
    try:
        result = json.loads(text)
    except ValueError as exc:
        raise InputError(f"{path}: not JSON ({exc})") from None
    if not isinstance(result, dict) or "dc" not in result or "components" not in result:
        raise InputError(f"{path}: not a fluxprobe RESULT.json (no dc / components)")
    if "exposure" not in result:
        raise InputError(f"{path}: RESULT.json has no exposure")
    return result


def run(args: argparse.Namespace) -> int:
    from .. import plots

    result = read_result(args.result)
    if args.spectrum_only:
        plots.plot_result_spectrum(result, args.output)
    else:
        plots.plot_result(result, args.output, sharp=args.sharp)
    return 0
