"""finufft tolerances asked of the installed library (probing/tolerance.py, issue 20).

finufft 2.6 refuses a tolerance below its rounding floor (``RuntimeError: FINUFFT eps
tolerance too small to achieve``); the floor grows with the mode count.  These tests run
against whatever finufft is installed, so a release that moves the floor again, or changes
how it says so, fails here first:

* the derived tolerance is accepted by real plans of many shapes (1-D, 2-D, float32,
  σ = 1.25, type 3), and transforms run at it;
* it is the floor, not a value far above it: a third of it is refused;
* what the results carry at that tolerance, against exact direct sums (128-bit phase words,
  themselves tested against Python integers in test_phase.py): the dead-time grid sums and
  the comb re-probe stay within ``eps_used`` of their ℓ¹ norm (finufft's documented
  meaning of the tolerance), where ``eps_used`` is raised above the 1e-13 / 1e-12 they ask.
"""

from __future__ import annotations

import warnings
from fractions import Fraction

import finufft
import numpy as np
import pytest

from fluxprobe.probing import tolerance as T
from fluxprobe.probing.deadtime import GRID_SUM_EPS, _grid_sums
from fluxprobe.probing.direct import probe_words
from fluxprobe.probing.phase import cycles_word, cycles_words, grid_words
from fluxprobe.probing.reprobe import plan_groups, probe_many
from fluxprobe.probing.stream import Stream

Q = 4e-12
SHAPES = [
    ((16,), "double", 0.0),
    ((4096,), "double", 0.0),
    ((1 << 17,), "double", 0.0),
    ((1 << 21,), "double", 0.0),
    ((1 << 17,), "double", 1.25),
    ((1 << 14,), "double", 2.0),
    ((512, 512), "double", 0.0),
    ((2048,), "float32", 1.25),
    ((64, 2048), "float32", 1.25),
    ((1024, 8192), "float32", 1.25),
]


def _run(shape, precision, up, eps, m=500):
    rng = np.random.default_rng(0)
    single = precision == "float32"
    real, cplx = (np.float32, np.complex64) if single else (np.float64, np.complex128)
    opts = {"upsampfac": up} if up else {}
    plan = finufft.Plan(1, shape, eps=eps, isign=-1, dtype=cplx, nthreads=1, **opts)
    plan.setpts(*[rng.uniform(-np.pi, np.pi, m).astype(real) for _ in shape])
    return plan.execute(np.ones(m, cplx))


@pytest.mark.parametrize("shape, precision, up", SHAPES)
def test_the_derived_tolerance_is_accepted_and_is_the_floor(shape, precision, up):
    eps = T.achievable(1e-16, shape, precision, up)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # finufft < 2.6 warns instead of refusing
        out = _run(shape, precision, up, eps)
    assert np.all(np.isfinite(out))
    floor = T.floor(shape, precision, up)
    assert eps == pytest.approx(T.MARGIN * floor)
    assert floor >= T.machine_eps(precision)
    with T._quiet_stderr(), pytest.raises((RuntimeError, Warning)):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            _run(shape, precision, up, floor / 3)


def test_a_tolerance_above_the_floor_is_kept():
    assert T.achievable(1e-6, (1 << 12,)) == 1e-6
    assert T.achievable(1e-16, (1 << 12,)) > 1e-16


def test_type3_tolerance_is_accepted():
    rng = np.random.default_rng(1)
    x_half, s_half = 0.025, 2 * np.pi * 4096 / 0.05  # a re-probe cluster's extents
    eps = T.achievable_type3(1e-12, x_half, s_half)
    x = rng.uniform(-x_half, x_half, 400)
    s = rng.uniform(-s_half, s_half, 50)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = finufft.nufft1d3(x, np.ones(400, complex), s, eps=eps, isign=-1)
    assert np.all(np.isfinite(out)) and eps >= 1e-12


def test_dead_time_grid_sums_carry_the_tolerance_they_state():
    """S(m·s) = Σ_τ e^{−2πi m s τ} for 2^17 grid points (finufft's floor for 2^18 modes is
    above the 1e-13 asked): every sampled value within eps_used·M of the exact sum."""
    rng = np.random.default_rng(3)
    w, m_photons, count = 0.01, 50_000, 1 << 17
    ticks = np.sort(rng.integers(0, round(w / Q), m_photons))
    step_word = cycles_word(Fraction(1) / Fraction(w) * Fraction(Q))
    got = _grid_sums(ticks, step_word, count)
    eps_used = T.achievable(GRID_SUM_EPS, 2 * count - 1)
    assert eps_used > GRID_SUM_EPS or finufft.__version__ < "2.6"
    ms = np.sort(rng.choice(count, 300, replace=False))
    hi, lo = grid_words(0, step_word, count)
    exact = probe_words(ticks, hi[ms], lo[ms], 1.0)
    err = np.max(np.abs(got[ms] - exact))
    assert err <= eps_used * m_photons, (err / m_photons, eps_used)


def test_comb_reprobe_carries_the_tolerance_it_states():
    """A laser comb of 2^15 harmonics (offsets ≤ 0.4/W): comb groups, whose NUFFT over
    the harmonic index cannot reach the 1e-12 asked on finufft 2.6; every sampled value
    within 10·eps_used·M/W of the exact sum (the Taylor sum's e^{πDW} ≤ 3.6 factor)."""
    rng = np.random.default_rng(4)
    w, m_photons, nh = 0.05, 5_000, 1 << 15
    st = Stream(np.sort(rng.integers(0, round(w / Q), m_photons)), Q, exposure_s=w)
    f = 10_000_013.0 * np.arange(1, nh + 1) + rng.uniform(-0.4, 0.4, nh) / w
    combs = [g for g in plan_groups(np.unique(f), w) if g.kind == "comb"]
    assert sum(g.members.size for g in combs) > 0.9 * nh
    got = probe_many(st, f)
    eps_used = T.achievable(1e-12, nh)
    idx = rng.choice(nh, 200, replace=False)
    hi, lo = cycles_words(f[idx], st.resolution)
    exact = probe_words(st.ticks, hi, lo, w)
    err = np.max(np.abs(got[idx] - exact))
    assert err <= 10 * eps_used * m_photons / w, (err * w / m_photons, eps_used)
