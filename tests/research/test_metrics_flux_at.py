"""``metrics.flux_at``: a flux function on a uniform grid through the NUFFT
(``FluxFunction.grid_values``) equals the direct sum (``evaluate``) within 10⁻⁹ of
``Σ|a|``, with an exact origin, a shorter last bin (:func:`bin_centres`) and times that
are not a grid; the truth is the plain cosine sum written here.  Deterministic."""

import math
from fractions import Fraction

import numpy as np
import pytest

from fluxprobe.probing.flux import FluxFunction
from fluxprobe.research.metrics import bin_centres, flux_at


def _truth(f, a, p, dc, t0: Fraction, t):
    # phases at the exact origin, reduced exactly; then the float offsets
    ph = np.array([p_k + 2 * math.pi * float((Fraction(f_k) * t0) % 1) for f_k, p_k in zip(f, p)])
    return dc + np.cos(np.outer(t, 2 * np.pi * f) + ph) @ a


@pytest.mark.parametrize("origin", [None, "0.0123456789"])
def test_grid_and_off_grid_times_equal_the_cosine_sum(origin, monkeypatch):
    grids = []
    real = FluxFunction.grid_values
    monkeypatch.setattr(
        FluxFunction,
        "grid_values",
        lambda self, *a, **kw: grids.append(a[2]) or real(self, *a, **kw),
    )
    rng = np.random.default_rng(4)
    k = 600
    f = rng.uniform(1e3, 4e9, k)
    a = rng.uniform(0, 1.0, k)
    p = rng.uniform(-np.pi, np.pi, k)
    dc = float(a.sum())
    ff = FluxFunction(dc, f, a, p)
    t0 = Fraction(origin) if origin else Fraction(0)
    tol = 1e-9 * a.sum()
    for t in (
        np.linspace(0.0, 2e-3, 20_001),  # uniform
        bin_centres(1e-7, 3e-11),  # uniform but for a shorter last bin
        np.sort(rng.uniform(0, 1e-6, 3000)),  # not a grid: evaluate
    ):
        y = flux_at(ff, t, origin=origin)
        assert y.shape == t.shape
        assert np.max(np.abs(y - _truth(f, a, p, dc, t0, t))) < tol
        assert np.max(np.abs(y - ff.evaluate(t, origin=origin))) < tol
    assert grids == [20_001, 3333]  # the two grids through the NUFFT, the third direct
