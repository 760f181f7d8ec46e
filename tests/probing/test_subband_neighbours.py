"""A sub-band keeps every grid point within ``margin`` of a detection: the mask path for
dense detections (α near 1) and the unique path for sparse ones give the obvious
reference (a set of every hit ± offset, clipped), exactly.  Property-based."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from fluxprobe.probing.subbands import _with_neighbours


@given(
    valid=st.integers(1, 3000),
    m=st.integers(0, 4),
    density=st.sampled_from([0.001, 0.05, 0.5, 1.0]),
    seed=st.integers(0, 2**31),
)
@settings(max_examples=200, deadline=None)
def test_neighbours_of_the_hits_are_the_reference_set(valid, m, density, seed):
    rng = np.random.default_rng(seed)
    hit = np.flatnonzero(rng.random(valid) < density)
    ref = sorted({min(max(h + o, 0), valid - 1) for h in hit.tolist() for o in range(-m, m + 1)})
    got = _with_neighbours(hit, m, valid)
    assert got.dtype == np.int64 or got.dtype == np.intp
    assert got.tolist() == ref
