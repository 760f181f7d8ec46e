"""Which RESULT a flux request means: the job's own, or one pixel's of a scan job."""

from __future__ import annotations

import pytest

from fluxprobe.errors import InputError, NotFound
from fluxprobe.server.routes.results import pixel_result

ACQ = {"dc": 1.0, "components": [], "exposure": 1.0}
SCAN = {"nx": 2, "ny": 2, "pixels": [1, 3], "results": [{"dc": 10.0}, {"dc": 30.0}]}


def test_an_acquisition_result_is_its_own_and_takes_no_pixel():
    assert pixel_result(ACQ, None) is ACQ
    with pytest.raises(InputError, match="only for scan results"):
        pixel_result(ACQ, 0)


def test_a_scan_result_is_chosen_by_pixel_index_not_position():
    assert pixel_result(SCAN, 3)["dc"] == 30.0
    assert pixel_result(SCAN, 1)["dc"] == 10.0
    with pytest.raises(NotFound, match="pixel 2 was not probed"):
        pixel_result(SCAN, 2)
    with pytest.raises(InputError, match="give pixel="):
        pixel_result(SCAN, None)
    one = {**SCAN, "pixels": [3], "results": [{"dc": 30.0}]}
    assert pixel_result(one, None)["dc"] == 30.0
