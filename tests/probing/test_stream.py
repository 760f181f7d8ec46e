"""Timestamp streams: validation with one-line messages, windows, thinning, channels."""

import numpy as np
import pytest

from fluxprobe.errors import StreamError
from fluxprobe.probing.stream import Stream


@pytest.mark.parametrize(
    "ticks, match",
    [
        (np.zeros((2, 3), dtype=np.int64), "1-D"),
        (np.array([], dtype=np.int64), "empty"),
        (np.array([1.0, 2.0]), "integers"),
        (np.array([0, 5, -3, 7]), r"negative tick -3 at index 2"),
        (np.array([0, 5, 4, 7]), r"not sorted.*index 2"),
        (np.array(["a", "b"]), "integers"),
    ],
)
def test_malformed_streams_are_refused_with_the_first_bad_index(ticks, match):
    with pytest.raises(StreamError, match=match) as info:
        Stream(ticks, 4e-12)
    assert "\n" not in str(info.value)


def test_ticks_beyond_exposure_are_refused():
    with pytest.raises(StreamError, match="index 2 lies beyond the exposure"):
        Stream(np.array([0, 10, 250]), 1e-9, exposure_s=200e-9)


def test_bad_resolution_and_exposure():
    with pytest.raises(StreamError):
        Stream(np.array([1, 2]), 1e-9, exposure_s=-1.0)
    with pytest.raises(ValueError):
        Stream(np.array([1, 2]), 0.0)


def test_defaults_and_window():
    s = Stream(np.array([0, 10, 20, 30, 99]), 1e-9)
    assert s.exposure_ticks == 100 and s.n == 5
    w = s.window(25e-9)
    assert w.n == 3 and w.exposure_ticks == 25 and np.array_equal(w.ticks, [0, 10, 20])
    with pytest.raises(StreamError, match="exceeds the exposure"):
        s.window(1e-6)
    with pytest.raises(StreamError, match="holds no timestamp"):
        Stream(np.array([50]), 1e-9, 100e-9).window(10e-9)


def test_thinning_is_bernoulli_and_seeded():
    s = Stream(np.arange(0, 200_000, 2), 1e-9)
    a = s.thin(0.25, seed=3)
    b = s.thin(0.25, seed=3)
    assert np.array_equal(a.ticks, b.ticks)
    # binomial(100000, 0.25): sd = 137; 5 sd bound
    assert abs(a.n - 25_000) < 5 * 137
    assert a.exposure_s == s.exposure_s
    with pytest.raises(StreamError):
        s.thin(0.0)


def test_channel_selection():
    s = Stream(np.array([1, 2, 3, 4]), 1e-9, channels=np.array([0, 1, 0, 1]))
    assert np.array_equal(s.select_channel(1).ticks, [2, 4])
    with pytest.raises(StreamError, match="channels present: \\[0, 1\\]"):
        s.select_channel(5)
