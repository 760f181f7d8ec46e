"""The checks of a run's request, apart from the devices: the acquisition and the scan
runs call them with their open lab, and the daemon calls them when a request is
submitted, with what its device worker reported (the galvo's limits, the scene's ranges),
so a request the run would refuse is refused at once, with the same reason.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from fluxprobe.drivers.galvo import GalvoLimits
from fluxprobe.drivers.tdc import check_exposure
from fluxprobe.errors import DeviceError, InputError

from .runs import ScanRequest

__all__ = ["TDC_CHANNELS", "check_acquisition_request", "check_scan_request", "check_range"]

TDC_CHANNELS = range(0, 5)  # the input channels a T2 photon record carries (0..4)


def check_range(r: Sequence[float], name: str) -> tuple[float, float]:
    """``(first, last)`` degrees as two finite floats (InputError otherwise)."""
    try:
        a, b = (float(v) for v in r)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be two numbers (first, last), got {r!r}") from None
    if not (math.isfinite(a) and math.isfinite(b)):
        raise InputError(f"{name} must be finite, got {r!r}")
    return a, b


def check_channels(channels: Sequence[int] | None) -> list[int] | None:
    """The TDC inputs to keep, sorted and unique; None or empty: every input."""
    if not channels:
        return None
    bad: list[object] = [c for c in channels if isinstance(c, bool) or not isinstance(c, int)]
    bad += [c for c in channels if isinstance(c, int) and c not in TDC_CHANNELS]
    if bad:
        raise InputError(
            f"channels: {bad[0]!r} is not a TDC input channel "
            f"({TDC_CHANNELS.start}..{TDC_CHANNELS.stop - 1})"
        )
    return sorted(set(channels))


def check_acquisition_request(
    exposure_s: float,
    channels: Sequence[int] | None,
    position: Sequence[float] | None,
    limits: GalvoLimits | None,
    *,
    has_galvo: bool,
) -> list[int] | None:
    """Check an acquisition's request; returns the channels to keep (None: all).

    Parameters
    ----------
    exposure_s : float
        Whole milliseconds.
    channels : sequence of int, optional
        TDC inputs to keep, each 0..4.
    position : (float, float), optional
        Galvo target, degrees.
    limits : GalvoLimits, optional
        The galvo's travel limits (None: not known; the target is then checked when the
        galvo moves).
    has_galvo : bool
        Whether a galvo is open.

    Raises
    ------
    InputError
        Bad exposure, channel or position (one line).
    DeviceError
        A position without a galvo.
    """
    check_exposure(exposure_s, "exposure_s")
    keep = check_channels(channels)
    if position is not None:
        x, y = check_range(position, "position_deg")
        if not has_galvo:
            raise DeviceError("no galvo is open to move to a position")
        if limits is not None:
            limits.check(x, y)
    return keep


def check_scan_request(
    request: ScanRequest,
    *,
    has_galvo: bool,
    limits: GalvoLimits | None,
    default_ranges: tuple[Sequence[float] | None, Sequence[float] | None] | None = (None, None),
    max_pixels: int = 10**7,
) -> tuple[tuple[float, float] | None, tuple[float, float] | None]:
    """Check a scan's request (:class:`~fluxprobe.lab.runs.ScanRequest`); returns its
    ``(x_range, y_range)`` in degrees (None only for a range not given while
    ``default_ranges`` is None).

    ``default_ranges`` are the simulated scene's ((None, None) for real devices, which
    need the ranges given; None: not known yet, a missing range is then not refused);
    both ends of both ranges must lie within ``limits`` when known.

    Raises
    ------
    InputError
        Bad grid, dwell, settle time or ranges (one line).
    DeviceError
        No galvo open.
    """
    dwell_s, settle_s = request.dwell_s, request.settle_s
    x_range: Sequence[float] | None = request.x_range
    y_range: Sequence[float] | None = request.y_range
    check_exposure(dwell_s, "dwell_time_s")
    nx, ny = int(request.nx), int(request.ny)
    if nx < 1 or ny < 1:
        raise InputError(f"nx and ny must be >= 1, got {nx} x {ny}")
    if nx * ny > max_pixels:
        raise InputError(f"{nx} x {ny} pixels is more than {max_pixels:.0e}".replace("e+0", "0^"))
    if not settle_s >= 0:
        raise InputError(f"settle time must be >= 0 seconds, got {settle_s}")
    if not has_galvo:
        raise DeviceError("a scan needs the galvos, and none is open")
    if default_ranges is None:  # the defaults are not known yet: check what is given
        return (
            None if x_range is None else check_range(x_range, "x range"),
            None if y_range is None else check_range(y_range, "y range"),
        )
    dx, dy = default_ranges
    x_range, y_range = x_range or dx, y_range or dy
    if x_range is None or y_range is None:
        raise InputError("give the x and y ranges of the scan for a real scanner")
    xr, yr = check_range(x_range, "x range"), check_range(y_range, "y range")
    if limits is not None:
        for x, y in ((xr[0], yr[0]), (xr[1], yr[1])):
            limits.check(x, y)
    return xr, yr
