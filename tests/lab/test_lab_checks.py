"""``fluxprobe.lab.checks``: what an acquisition or a scan refuses before it starts (the
runs call these with their lab, the daemon at submission with the worker's report)."""

from __future__ import annotations

import pytest

from fluxprobe.drivers.galvo import GalvoLimits
from fluxprobe.errors import DeviceError, InputError
from fluxprobe.lab import ScanRequest
from fluxprobe.lab.checks import check_acquisition_request, check_scan_request

LIM = GalvoLimits(-10.0, 10.0, -5.0, 5.0)


def test_acquisition_channels_and_position():
    ok = check_acquisition_request(0.01, [3, 1, 1], (10.0, -5.0), LIM, has_galvo=True)
    assert ok == [1, 3]  # sorted, unique; the limits are inclusive
    assert check_acquisition_request(0.01, [], None, None, has_galvo=False) is None
    for bad, why in (([5], "5"), ([-1], "-1"), ([True], "True"), ([1.5], "1.5")):
        with pytest.raises(InputError, match=f"channels: {why} is not a TDC input"):
            check_acquisition_request(0.01, bad, None, LIM, has_galvo=True)
    with pytest.raises(InputError, match="beyond the limits"):
        check_acquisition_request(0.01, None, (0.0, 5.5), LIM, has_galvo=True)
    with pytest.raises(InputError, match="finite"):
        check_acquisition_request(0.01, None, (float("nan"), 0.0), LIM, has_galvo=True)
    with pytest.raises(DeviceError, match="no galvo"):
        check_acquisition_request(0.01, None, (0.0, 0.0), None, has_galvo=False)
    check_acquisition_request(0.01, None, (50.0, 0.0), None, has_galvo=True)  # limits unknown
    with pytest.raises(InputError, match="exposure_s"):
        check_acquisition_request(0.0005, None, None, LIM, has_galvo=True)


def test_scan_ranges_against_limits_and_defaults():
    kw = dict(has_galvo=True, limits=LIM)
    assert check_scan_request(ScanRequest(4, 4, 0.01), default_ranges=((-1, 1), (-2, 2)), **kw) == (
        (-1.0, 1.0),
        (-2.0, 2.0),
    )
    with pytest.raises(InputError, match="beyond the limits"):
        check_scan_request(ScanRequest(4, 4, 0.01, x_range=(-11, 0), y_range=(0, 1)), **kw)
    with pytest.raises(InputError, match="real scanner"):
        check_scan_request(ScanRequest(4, 4, 0.01, x_range=(-1, 1)), **kw)  # no scene defaults
    # defaults not known yet (daemon before its worker reported): the given ones checked
    assert check_scan_request(
        ScanRequest(4, 4, 0.01, x_range=(-1, 1)), default_ranges=None, **kw
    ) == (
        (-1, 1),
        None,
    )
    with pytest.raises(InputError, match="x range"):
        check_scan_request(ScanRequest(4, 4, 0.01, x_range=("a", 1)), default_ranges=None, **kw)
    with pytest.raises(InputError, match="more than 10\\^6"):
        check_scan_request(ScanRequest(1001, 1000, 0.01), max_pixels=10**6, **kw)
    with pytest.raises(DeviceError, match="needs the galvos"):
        check_scan_request(ScanRequest(4, 4, 0.01), has_galvo=False, limits=None)
