"""Dead-time compensation of every pixel at a shared lattice (probing.imaging.deadtime).

The matrix-free solve is checked against what does not share its code: the dense Gram
matrix of the direct engine (:func:`probing.deadtime.active_gram`, itself checked against
quadrature in test_deadtime.py) and the dense per-pixel solve of
:func:`probing.deadtime.compensate` (its direct GEMM engine: the frequencies are off the 1/W
grid).  Fundamentals are chosen so that every lattice frequency ``h·F₁ + c·F₂`` is exact in
float64 (the lattice path uses the exact lattice, the dense path the float frequencies).
Ground truth for the amplitudes is the simulator's incident flux.
"""

import numpy as np
import pytest

from fluxprobe.errors import InputError
from fluxprobe.probing.deadtime import DeadTimeSolver, active_gram, compensate
from fluxprobe.probing.imaging.deadtime import (
    _Pixel,
    _Plan,
    compensate_pixels,
    lattice_applicable,
)
from fluxprobe.probing.imaging.fset import FrequencySet, expand_lattice
from fluxprobe.probing.simulate import scene_from_dict, simulate
from fluxprobe.probing.stream import Stream

F1, F2 = 1.0e6, 107.5  # h·F1 + c·F2 exact in float64; F2·W = 1.075: off the 1/W grid
D = 250e-9
W = 0.01


def _stream(seed, dc=1.2e6, dead=D, tones=None):
    tones = tones or [
        (F1, 4e5, 0.3),
        (2 * F1, 2e5, 1.0),
        (F1 + F2, 1e5, -0.5),
        (F2, 3e5, 2.0),
        (3 * F2, 1e5, 0.1),
        (F1 - 2 * F2, 5e4, 0.7),
    ]
    sc = scene_from_dict(
        {
            "exposure_s": W,
            "seed": seed,
            "sources": [
                {
                    "type": "sinusoids",
                    "dc_cps": dc,
                    "tones": [
                        {"frequency_hz": f, "amplitude_cps": a, "phase_rad": p} for f, a, p in tones
                    ],
                }
            ],
            "detector": {"dead_time_s": dead},
        }
    )
    return simulate(sc), tones


def _fset(h_max=5e6, b_max=2e3, cross=2):
    return expand_lattice([F1, F2], harmonic_max_hz=[h_max, b_max], cross_orders=cross)


def _irregular(s: Stream) -> Stream:
    """Add photons closer than d to their successor and one within d of the window's end:
    dead intervals cut short (d_i < d), the case the engines treat photon by photon."""
    t = s.ticks
    q = float(s.resolution)
    extra = [int(t[10]) - int(20e-9 / q), int(t[500]) - int(100e-9 / q), s.exposure_ticks - 7]
    ticks = np.unique(np.concatenate([t, np.array(extra, np.int64)]))
    return Stream(ticks, s.resolution, s.exposure_ticks * s.resolution)


@pytest.mark.parametrize("irregular", [False, True])
def test_operator_is_the_dense_gram(irregular):
    """G x of the matrix-free operator (every coupling term) equals the direct engine's
    dense Gram matrix times x, for random conjugate-symmetric x (real fluxes: the solve's
    iterates), to 1e-11 of ‖x‖."""
    s, _ = _stream(1)
    if irregular:
        s = _irregular(s)
    fs = _fset()
    plan = _Plan(fs, s.resolution, s.exposure_ticks, D, 1e-10)
    op = _Pixel(plan, s.ticks)
    if irregular:
        assert op.irr.size >= 3
    g = active_gram(s, fs.frequencies, D)  # ν = [0, f, −f], as the plan's vector
    assert plan.symmetric
    rng = np.random.default_rng(7)
    k = fs.size
    for _ in range(3):
        x = np.empty(g.shape[0], np.complex128)
        x[0] = rng.normal()
        x[1 : 1 + k] = rng.normal(size=k) + 1j * rng.normal(size=k)
        x[1 + k :] = x[1 : 1 + k].conj()
        np.testing.assert_allclose(op(x), g @ x, rtol=0, atol=1e-11 * np.linalg.norm(x))
    # the measurements are the probing sums S(ν)/W
    nu = np.concatenate([[0.0], fs.frequencies, -fs.frequencies])
    tt = s.seconds()
    b = np.array([np.exp(-2j * np.pi * f * tt).sum() for f in nu]) / W
    np.testing.assert_allclose(op.b, b, rtol=0, atol=1e-9 * s.n / W)


@pytest.mark.parametrize(("irregular", "refine"), [(False, True), (True, True), (False, False)])
def test_equals_the_dense_per_pixel_solve(irregular, refine):
    """Coefficients and dc equal compensate()'s dense direct solve to 1e-8 of dc (the solve
    stops at relative residual 1e-9; G is well posed, no regularisation on either side);
    ``refine=False`` is the fallback, plain CG on the whole G."""
    pix = []
    for seed in (2, 3):
        s, _ = _stream(seed)
        pix.append(_irregular(s) if irregular else s)
    fs = _fset()
    res = compensate_pixels(
        [s.ticks for s in pix], fs, D, resolution_s=pix[0].resolution,
        window_ticks=pix[0].exposure_ticks, workers=2, refine=refine,
    )  # fmt: skip
    for i, s in enumerate(pix):
        ref = compensate(s, fs.frequencies, D, solver=DeadTimeSolver(method="direct"))
        assert ref.method == "direct" and ref.regularization == 0.0
        assert ref.frequencies.size == fs.size
        np.testing.assert_allclose(res.dc[i], ref.dc, rtol=1e-8)
        np.testing.assert_allclose(
            res.coefficients[i], ref.coefficients, rtol=0, atol=1e-8 * ref.dc
        )
        assert res.regularization[i] == 0.0
        # the Lanczos estimate of cond(G) against the dense one
        assert abs(res.condition[i] / ref.condition - 1) < 0.05
        if refine:
            assert 0 < res.info["coupling_terms"][i] <= 4 * res.info["taylor_degree"]
        else:
            assert res.info["coupling_terms"][i] == -1


def test_general_path_for_any_vector():
    """Without the symmetry (the plan's general path) G x holds for any complex x."""
    s, _ = _stream(1)
    fs = _fset()
    plan = _Plan(fs, s.resolution, s.exposure_ticks, D, 1e-10)
    plan.symmetric = False
    op = _Pixel(plan, s.ticks)
    g = active_gram(s, fs.frequencies, D)
    x = np.array([1, 1j]) @ np.random.default_rng(8).normal(size=(2, g.shape[0]))
    np.testing.assert_allclose(op(x), g @ x, rtol=0, atol=1e-11 * np.linalg.norm(x))


def test_one_fundamental():
    """A single fundamental (the SPAD array's blade lines): every line is fast, DC alone is
    slow."""
    tones = [(2e3, 3e5, 0.4), (4e3, 1e5, -1.0), (6e3, 5e4, 2.0)]
    s, _ = _stream(4, tones=tones)
    fs = expand_lattice([2e3], harmonic_max_hz=[2e4])
    res = compensate_pixels(
        [s.ticks], fs, D, resolution_s=s.resolution, window_ticks=s.exposure_ticks
    )
    ref = compensate(s, fs.frequencies, D, solver=DeadTimeSolver(method="direct"))
    np.testing.assert_allclose(res.coefficients[0], ref.coefficients, rtol=0, atol=1e-8 * ref.dc)
    np.testing.assert_allclose(res.dc[0], ref.dc, rtol=1e-8)


def test_recovers_the_incident_flux():
    """At 23 % loss the compensated dc and amplitudes are the simulator's incident ones
    within 5σ (σ of an amplitude ≈ √(2N)/(W·a), a the active fraction; of dc ≈ √N/(W·a);
    Gaussian false-failure probability < 1e-5 for the 7 checks), while the detected dc is
    more than 15 % low."""
    s, tones = _stream(5)
    fs = _fset()
    res = compensate_pixels(
        [s.ticks], fs, D, resolution_s=s.resolution, window_ticks=s.exposure_ticks
    )
    gaps = np.minimum(np.diff(np.append(s.ticks, s.exposure_ticks)) * float(s.resolution), D)
    active = 1 - gaps.sum() / W
    assert s.n / W < 0.85 * 1.2e6
    assert abs(res.dc[0] - 1.2e6) < 5 * np.sqrt(s.n) / (W * active)
    sigma = np.sqrt(2 * s.n) / (W * active)
    for f, a, _ in tones:
        k = int(np.searchsorted(fs.frequencies, f))
        assert fs.frequencies[k] == f
        assert abs(2 * abs(res.coefficients[0, k]) - a) < 5 * sigma, (f, a)


def test_pixels_without_photons_keep_the_measured_dc():
    s, _ = _stream(6)
    fs = _fset()
    res = compensate_pixels(
        [s.ticks, np.zeros(0, np.int64), s.ticks[:1]], fs, D, resolution_s=s.resolution,
        window_ticks=s.exposure_ticks,
    )  # fmt: skip
    assert res.dc[1] == 0.0 and res.dc[2] == 1 / W
    assert np.all(res.coefficients[1:] == 0) and np.all(np.isnan(res.condition[1:]))
    assert np.isfinite(res.condition[0])


def test_applicability_reasons():
    assert lattice_applicable(_fset(), D) is None
    three = expand_lattice([F1, F2, 33.0], harmonic_max_hz=[5e6, 2e3, 500])
    assert "two fundamentals" in lattice_applicable(three, D)
    extra = expand_lattice([F1, F2], harmonic_max_hz=[5e6, 2e3], extra_hz=[12345.6])
    assert "extra" in lattice_applicable(extra, D)
    given = FrequencySet.from_frequencies([1e3, 2e3])
    assert lattice_applicable(given, D) is not None
    # slow lines turning too far within the dead time
    slow = expand_lattice([F1, F2], harmonic_max_hz=[5e6, 2e5])
    assert "dead time" in lattice_applicable(slow, 5e-6) or "below" in lattice_applicable(
        slow, 5e-6
    )
    with pytest.raises(InputError, match="lattice dead-time"):
        compensate_pixels([np.arange(10)], given, D, resolution_s=4e-12, window_ticks=100)


@pytest.mark.parametrize("noise", [1e-3, 1e-2])
def test_noise_relative_stop_stays_below_the_shot_noise(noise):
    """``noise`` (the stopping rule of ``image --dead-time``): the whole solution vector
    (dc and every ±f coefficient) is within ``noise·σ`` in ℓ2 of the dense direct solve,
    σ = √(N/2)/W the shot noise of one coefficient's real or imaginary part, so no
    coefficient moves by more; and it gets there with fewer coupling terms than tol=1e-9."""
    pix = [_stream(seed)[0] for seed in (2, 3)]
    fs = _fset()
    kw = {"resolution_s": pix[0].resolution, "window_ticks": pix[0].exposure_ticks}
    ticks = [s.ticks for s in pix]
    fast = compensate_pixels(ticks, fs, D, noise=noise, **kw)
    exact = compensate_pixels(ticks, fs, D, **kw)
    for i, s in enumerate(pix):
        ref = compensate(s, fs.frequencies, D, solver=DeadTimeSolver(method="direct"))
        sigma = np.sqrt(s.n / 2) / W
        dc_err = abs(fast.dc[i] - ref.dc)
        err = np.sqrt(dc_err**2 + 2 * np.sum(np.abs(fast.coefficients[i] - ref.coefficients) ** 2))
        assert err <= noise * sigma, (err / sigma, noise)
        assert fast.info["coupling_terms"][i] < exact.info["coupling_terms"][i]
    assert fast.info["noise"] == noise


@pytest.mark.parametrize("bad", [0.0, 1.0, -1e-3, float("nan")])
def test_noise_out_of_range_is_refused(bad):
    s, _ = _stream(6)
    with pytest.raises(InputError, match="noise"):
        compensate_pixels([s.ticks], _fset(), D, resolution_s=s.resolution,
                          window_ticks=s.exposure_ticks, noise=bad)  # fmt: skip
