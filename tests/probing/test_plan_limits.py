"""Band steps too small for any plan are refused at parse and resolve time (issue 14,
finding 8: a band step of 5e-324 Hz gave the daemon a 500)."""

from __future__ import annotations

import numpy as np
import pytest

from fluxprobe.errors import PlanError
from fluxprobe.probing.plan import MAX_BAND_FREQUENCIES, BandSpec, parse_band, resolve_bands
from fluxprobe.probing.stream import Stream


@pytest.mark.parametrize(
    "text", ["1:2:5e-324", "0:1e10:1e-300", "1e6:1e7:1e-10", "1:1e999", "1:2@5e-324", "1:2@1e999"]
)
def test_parse_band_refuses_subnormal_or_countless_steps(text):
    with pytest.raises(PlanError, match="bad band"):
        parse_band(text)


def test_parse_band_keeps_fine_but_countable_steps():
    b = parse_band("1e6:1e7:1e-6")  # 9e12 frequencies: countable, a limit's business
    assert b.step_hz == 1e-6 and (b.fmax_hz - b.fmin_hz) / b.step_hz < MAX_BAND_FREQUENCIES


def test_resolve_bands_refuses_a_band_beyond_2_to_the_53_without_a_limit():
    s = Stream(np.arange(0, 10**6, 1000, dtype=np.int64), 1e-12, 1e-6)
    with pytest.raises(PlanError, match="2\\^53"):
        resolve_bands(s, [BandSpec(0.0, 1e11, 5e-324)], max_frequencies=None)
    (band,) = resolve_bands(s, [BandSpec(1e9, 2e9, 1e6)], max_frequencies=None)
    assert band.count == 1001  # exact: 1e9 + k·1e6, k = 0..1000
