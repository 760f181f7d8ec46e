"""OpenCL engine against the exact numpy reference (and Python integers), on any device.

Runs on PoCL's CPU device in CI; skipped cleanly where pyopencl or every device is missing.
Tolerances: "float64" must agree with :func:`probing.probe.probe_words` to 1e-9 of the noise
level √M/W; "fixed" is held to its stated target (engine docstring): every term within
2^-22 of e^{−iθ}, so |Δp| ≤ 2^-22·M/W always and ≤ 1e-6·√M/W for incoherent phases.
"""

from __future__ import annotations

import logging
import math
import sys
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import fluxprobe.probing.opencl as ocl
from fluxprobe.errors import FluxprobeError, InputError
from fluxprobe.probing.direct import probe_words as reference
from fluxprobe.probing.opencl import adapter
from fluxprobe.probing.phase import (
    TWO64,
    TWO128,
    cycles_words,
    exact_resolution,
    grid_words,
    phase_words,
    word_to_radians,
)

FIXED_TERM = 2.0**-22  # stated per-term accuracy of "fixed"


@pytest.fixture(scope="module")
def engine():
    ok = ocl.available()
    if not ok:
        pytest.skip(f"no OpenCL device: {ok.reason}")
    return ocl.OpenCLEngine()


def _noise(m, window_s=1.0):
    return math.sqrt(m) / window_s


def _random_words(rng, k):
    return (rng.integers(0, 2**64, k, dtype=np.uint64), rng.integers(0, 2**64, k, dtype=np.uint64))


def test_import_does_not_load_pyopencl():
    import subprocess

    code = "import probing.opencl, sys; assert 'pyopencl' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_random_words_float64_and_fixed(engine, rng):
    m, k = 3000, 300
    ticks = np.sort(rng.integers(0, 2**62, m))
    hi, lo = _random_words(rng, k)
    ref = reference(ticks, hi, lo, 0.25)
    got = engine.probe_words(ticks, hi, lo, 0.25, precision="float64")
    assert np.max(np.abs(got - ref)) <= 1e-9 * _noise(m, 0.25)
    fixed = engine.probe_words(ticks, hi, lo, 0.25, precision="fixed")
    assert np.max(np.abs(fixed - ref)) <= 1e-6 * _noise(m, 0.25)


def test_few_frequencies_many_ticks(engine, rng):
    """The narrow work-group layout (K < 32) with ticks split over many groups."""
    m = 200_000
    ticks = np.sort(rng.integers(0, 2**50, m))
    hi, lo = _random_words(rng, 3)
    ref = reference(ticks, hi, lo, 2.0)
    for prec, tol in (("float64", 1e-9), ("fixed", 1e-6)):
        got = engine.probe_words(ticks, hi, lo, 2.0, precision=prec)
        assert np.max(np.abs(got - ref)) <= tol * _noise(m, 2.0), prec


def test_hour_at_1ps_near_100ghz_and_nyquist(engine, rng):
    """n up to 3.6e15: float64 seconds would lose the phase; the words must not."""
    q = exact_resolution("1e-12")
    m = 20_000
    ticks = np.sort(rng.integers(0, 3_600 * 10**12, m))
    ticks[-1] = 3_600 * 10**12 - 1
    window_s = 3600.0
    freqs = np.concatenate(
        [100e9 + rng.uniform(-1, 1, 20), 0.5e12 - rng.uniform(0, 1e3, 20), [0.5e12]]
    )
    hi, lo = cycles_words(freqs, q)
    ref = reference(ticks, hi, lo, window_s)
    got = engine.probe_words(ticks, hi, lo, window_s, precision="float64")
    assert np.max(np.abs(got - ref)) <= 1e-9 * _noise(m, window_s)
    fixed = engine.probe_words(ticks, hi, lo, window_s, precision="fixed")
    assert np.max(np.abs(fixed - ref)) <= 1e-6 * _noise(m, window_s)
    # At exactly 1/(2Q) every tick contributes (-1)^n: exact in both precisions.
    exact_nyq = sum((-1) ** (int(n) & 1) for n in ticks) / window_s
    assert abs(got[-1] - exact_nyq) <= 1e-12 * m / window_s
    assert abs(fixed[-1] - exact_nyq) <= 1e-12 * m / window_s


def test_against_python_fractions(engine, rng):
    """A few terms summed with exact rational phases, independent of probing.phase."""
    q = exact_resolution("1e-12")
    ticks = np.array(sorted(rng.integers(0, 3_600 * 10**12, 64).tolist()), dtype=np.int64)
    freqs = np.array([100e9 + 0.123456789, 499.99999e9, 1234.5])
    hi, lo = cycles_words(freqs, q)
    got = engine.probe_words(ticks, hi, lo, 1.0, precision="float64")
    fixed = engine.probe_words(ticks, hi, lo, 1.0, precision="fixed")
    for i, f in enumerate(freqs.tolist()):
        fr = Fraction(f) * q
        exact = 0j
        for n in ticks.tolist():
            cyc = (fr * n) % 1
            exact += complex(math.cos(2 * math.pi * cyc), -math.sin(2 * math.pi * cyc))
        assert abs(got[i] - exact) <= 1e-12 * ticks.size
        assert abs(fixed[i] - exact) <= FIXED_TERM * ticks.size


def test_per_term_accuracy(engine, rng):
    """One tick per pixel isolates single terms: float64 ~1 ulp, fixed within 2^-22."""
    n_pix, k = 5000, 40
    ticks = rng.integers(0, 2**63, n_pix)
    offsets = np.arange(n_pix + 1, dtype=np.int64)
    hi, lo = _random_words(rng, k)
    exact = np.exp(-1j * word_to_radians(phase_words(ticks[:, None], hi[None, :], lo[None, :])))
    got = engine.probe_pixels(ticks, offsets, 1.0, hi, lo, precision="float64")
    assert np.max(np.abs(got - exact)) <= 1e-15
    fixed = engine.probe_pixels(ticks, offsets, 1.0, hi, lo, precision="fixed")
    assert np.max(np.abs(fixed - exact)) <= FIXED_TERM


def test_fixed_worst_case_coherent_terms(engine, rng):
    """All terms equal: errors add coherently (bound M·2^-22) and the float32 sums must be
    compensated (uncompensated float32 lanes of ~1500 terms are off by ~10^-4 relative)."""
    m = 200_000
    hi, lo = _random_words(rng, 40)
    ticks = np.full(m, 987_654_321_123, dtype=np.int64)
    ref = reference(ticks[:1], hi, lo, 1.0) * m
    fixed = engine.probe_words(ticks, hi, lo, 1.0, precision="fixed")
    err = np.abs(fixed - ref)
    assert np.max(err) <= FIXED_TERM * m
    got = engine.probe_words(ticks, hi, lo, 1.0, precision="float64")
    assert np.max(np.abs(got - ref)) <= 1e-9 * _noise(m)


def test_grid_matches_grid_words(engine, rng):
    m, count = 2000, 300
    ticks = np.sort(rng.integers(0, 2**55, m))
    start = int(rng.integers(0, 2**63)) << 65 | int(rng.integers(0, 2**63))
    step = int(rng.integers(0, 2**62)) << 40 | int(rng.integers(0, 2**63))
    cases = [(start, step), (TWO128 - 5 * step, step)]  # second one wraps past 2^128
    for s, d in cases:
        hi, lo = grid_words(s, d, count)
        ref = reference(ticks, hi, lo, 1.0)
        for prec, tol in (("float64", 1e-9), ("fixed", 1e-6)):
            got = engine.probe_grid(ticks, s, d, count, 1.0, precision=prec)
            assert np.max(np.abs(got - ref)) <= tol * _noise(m), prec
    hi, lo = grid_words(start, step, count)
    pair = engine.probe_grid(ticks, (start >> 64, start % TWO64), (step >> 64, step % TWO64),
                             count, 1.0)  # fmt: skip
    assert np.max(np.abs(pair - reference(ticks, hi, lo, 1.0))) <= 1e-9 * _noise(m)


def test_pixels_match_per_pixel_reference(engine, rng):
    n_pix, k = 60, 70
    counts = rng.integers(0, 400, n_pix)
    counts[3] = 0
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    ticks = np.concatenate([np.sort(rng.integers(0, 2**48, c)) for c in counts])
    windows = rng.uniform(0.5, 2.0, n_pix)
    hi, lo = _random_words(rng, k)
    ref = np.stack([reference(ticks[offsets[p] : offsets[p + 1]], hi, lo, windows[p])
                    for p in range(n_pix)])  # fmt: skip
    noise = np.sqrt(np.maximum(counts, 1)) / windows
    for prec, tol in (("float64", 1e-9), ("fixed", 1e-6)):
        got = engine.probe_pixels(ticks, offsets, windows, hi, lo, precision=prec)
        assert got.shape == (n_pix, k)
        assert np.all(np.abs(got - ref).max(axis=1) <= tol * noise), prec
    assert np.all(got[3] == 0)


@settings(max_examples=8, deadline=None)
@given(
    st.integers(1, 700),
    st.integers(1, 90),
    st.integers(1, 300),
    st.integers(1, 64),
    st.integers(0, 2**32),
)
def test_chunking_does_not_change_results(engine, m, k, max_ticks, max_freqs, seed):
    rng = np.random.default_rng(seed)
    ticks = np.sort(rng.integers(0, 2**60, m))
    hi, lo = _random_words(rng, k)
    offsets = np.array([0, m // 3, m // 3, m], dtype=np.int64)
    whole = engine.probe_words(ticks, hi, lo, 1.0)
    pixels_whole = engine.probe_pixels(ticks, offsets, 1.0, hi, lo)
    saved = engine.max_ticks, engine.max_freqs
    try:
        engine.max_ticks, engine.max_freqs = max_ticks, max_freqs
        chunked = engine.probe_words(ticks, hi, lo, 1.0)
        pixels = engine.probe_pixels(ticks, offsets, 1.0, hi, lo)
    finally:
        engine.max_ticks, engine.max_freqs = saved
    assert np.max(np.abs(chunked - whole)) <= 1e-12 * m
    assert np.max(np.abs(pixels - pixels_whole)) <= 1e-12 * m


def test_broken_kernel_is_wrapped_with_numbered_source(engine, caplog):
    ctx = adapter.open_device()
    src = "__kernel void k(__global float *x)\n{\n    x[0] = undefined_name;\n}\n"
    with caplog.at_level(logging.ERROR, logger="fluxprobe.probing.opencl.adapter"):
        with pytest.raises(ocl.KernelBuildError) as info:
            ctx.build([("broken.cl", src)], ["-D", "X=1"])
    err = info.value
    assert isinstance(err, FluxprobeError)
    msg = str(err)
    assert "\n" not in msg and "hint:" in msg
    assert "broken.cl:3" in msg and "undefined_name" in msg
    assert "broken.cl:   3 |     x[0] = undefined_name;" in err.numbered_source
    assert "broken.cl:   3 |" in caplog.text and "undefined_name" in caplog.text


def test_device_selection_setting(engine, monkeypatch):
    info = engine.describe()
    assert ocl.available(info["device"])
    bad = ocl.available("no-such-device-xyz")
    assert not bad and ocl.DEVICE_ENV in bad.reason and "\n" not in bad.reason
    monkeypatch.setenv(ocl.DEVICE_ENV, "no-such-device-xyz")
    assert not ocl.available()
    with pytest.raises(ocl.OpenCLUnavailable):
        ocl.OpenCLEngine()
    fallback = ocl.default_engine()
    assert isinstance(fallback, ocl.NumpyEngine)
    assert "no-such-device-xyz" in fallback.describe()["reason"]
    monkeypatch.setenv(ocl.DEVICE_ENV, info["device_type"].lower() + ":0")
    assert ocl.available()
    n_dev = len(ocl.list_devices())
    assert not ocl.available(f"{info['device_type'].lower()}:{n_dev}")


def test_unavailable_when_pyopencl_missing(monkeypatch):
    monkeypatch.setattr(adapter, "_cl", None)
    monkeypatch.setattr(adapter, "_cl_import_error", None)
    monkeypatch.setitem(sys.modules, "pyopencl", None)  # import raises ImportError
    status = ocl.available()
    assert not status and "pyopencl cannot be imported" in status.reason
    assert ocl.list_devices() == []
    assert isinstance(ocl.default_engine(), ocl.NumpyEngine)


def test_numpy_engine_same_answers(engine, rng):
    m, k = 500, 40
    ticks = np.sort(rng.integers(0, 2**56, m))
    hi, lo = _random_words(rng, k)
    offsets = np.array([0, 100, 100, 500], dtype=np.int64)
    npe = ocl.NumpyEngine()
    tol = 1e-9 * _noise(m)
    assert np.max(np.abs(npe.probe_words(ticks, hi, lo, 1.0) - engine.probe_words(
        ticks, hi, lo, 1.0))) <= tol  # fmt: skip
    s, d = 3 << 100, 7 << 70
    assert np.max(np.abs(npe.probe_grid(ticks, s, d, k, 1.0) - engine.probe_grid(
        ticks, s, d, k, 1.0))) <= tol  # fmt: skip
    assert np.max(np.abs(npe.probe_pixels(ticks, offsets, [1, 2, 3], hi, lo) - engine.probe_pixels(
        ticks, offsets, [1, 2, 3], hi, lo))) <= tol  # fmt: skip


def test_bad_input_names_the_argument(engine):
    hi = np.zeros(3, np.uint64)
    with pytest.raises(InputError, match="ticks"):
        engine.probe_words(np.zeros(4, np.float64), hi, hi, 1.0)
    with pytest.raises(InputError, match="precision"):
        engine.probe_words(np.zeros(4, np.int64), hi, hi, 1.0, precision="float32")
    with pytest.raises(InputError, match="window_s"):
        engine.probe_words(np.zeros(4, np.int64), hi, hi, -1.0)
    with pytest.raises(InputError, match="offsets"):
        engine.probe_pixels(np.zeros(4, np.int64), np.array([0, 5]), 1.0, hi, hi)
    assert engine.probe_words(np.zeros(0, np.int64), hi, hi, 1.0).shape == (3,)


def test_a_platform_that_cannot_build_is_skipped_and_named(engine, monkeypatch):
    """Two platforms, the first of which enumerates a device but cannot build (as PyPI's
    pocl-binary-distribution 3.0 on this CPU: "unknown target CPU 'generic'"): the setting
    left empty picks the one that builds; naming the broken one is refused in one line that
    names its runtime; the probe runs once per device."""
    real = adapter._enumerate()
    info0, dev0 = next((i, d) for i, d in real if adapter.build_check(i, d) is None)

    class BrokenDevice:  # what pyopencl hands out for a device whose compiler fails
        pass

    import dataclasses

    broken = dataclasses.replace(
        info0,
        platform_index=9,
        device_index=0,
        name="pthread-generic",
        platform_version="OpenCL 3.0 PoCL 3.0-rc2 (broken test runtime)",
    )
    monkeypatch.setattr(adapter, "_enumerate", lambda: [(broken, BrokenDevice()), (info0, dev0)])
    calls = []
    run_probe = adapter._run_probe
    monkeypatch.setattr(adapter, "_run_probe", lambda i, d: calls.append(i) or run_probe(i, d))
    monkeypatch.setattr(adapter, "_probed", {})
    monkeypatch.delenv(ocl.DEVICE_ENV, raising=False)
    ok = ocl.available()
    assert ok and ok.info == info0
    assert ocl.available() and len(calls) == 2  # each device probed once
    bad = ocl.available("9:0")
    assert not bad and "\n" not in bad.reason
    assert "PoCL 3.0-rc2 (broken test runtime)" in bad.reason and "cannot build" in bad.reason
    with pytest.raises(InputError, match="engine opencl: OpenCL runtime"):
        ocl.require_available("engine opencl", "9:0")
    monkeypatch.setattr(adapter, "_enumerate", lambda: [(broken, BrokenDevice())])
    none = ocl.available()
    assert not none and "cannot build kernels" in none.reason
    assert isinstance(ocl.default_engine(), ocl.NumpyEngine)
