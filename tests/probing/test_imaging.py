"""Imaging on a small simulated fan scan (seed E.3.1), against the simulator's analytic flux.

One 8×6 serpentine scan at 50 ms per pixel (≈2k photons on the bright pixels), random
lab start per pixel as in a real scan; sync edges and blade markers in each pixel's ticks.
Deterministic (fixed seeds): the thresholds below have margins ≥ 1.5× over the values
measured at this seed.
"""

import sys
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from fluxprobe.errors import InputError
from fluxprobe.probing.flux import FluxFunction
from fluxprobe.probing.imaging import (
    FrequencySet,
    PixelEngine,
    align_pixels,
    discover_frequencies,
    expand_lattice,
    frame_means,
    histogram_frames,
    probe_pixels,
    series_offset,
    tone_map,
    window_means,
)

sys.path.insert(0, str(Path(__file__).parent))
from imaging_sim import fan_scan  # noqa: E402

LASER, BLADES = 20e6, 108.0


@pytest.fixture(scope="module")
def scan():
    return fan_scan(nx=8, ny=6, dwell_s=0.05, seed=0)


@pytest.fixture(scope="module")
def fset():
    return expand_lattice([LASER, BLADES], harmonic_max_hz=[15e9, 1e5], cross_orders=2)


@pytest.fixture(scope="module")
def aligned(scan):
    return align_pixels(
        scan.n_pixels,
        scan.q,
        sync_hz=LASER,
        sync_ticks=scan.sync_ticks,
        marker_ticks=scan.marker_ticks,
        marker_bits=scan.marker_bits,
    )


@pytest.fixture(scope="module")
def coefs(scan, fset, aligned):
    return probe_pixels(
        scan.ticks, fset, resolution_s=scan.q, window_s=scan.dwell_s, origins=aligned.origins
    )


def _bright(scan):
    return [p for p in range(scan.n_pixels) if scan.ticks[p].size > 500 and scan.tof_s(p)]


def _fan(scan):
    def gated(p):
        return any(d.get("type") == "gated" for d in scan.lab.sources_at(*scan.positions[p]))

    return [p for p in _bright(scan) if gated(p)]


def _peak_times(fset, coefs, pixels):
    laser = fset.orders[:, 1] == 0  # the laser's harmonics: the pulse shape
    fr = frame_means(
        coefs.dc[pixels],
        fset.frequencies[laser],
        coefs.coefficients[pixels][:, laser],
        start_s=0,
        fps=62.5e9,
        n_frames=3125,  # one 50 ns period in 16 ps frames
    )
    return np.argmax(fr, axis=0) * 16e-12


def test_lattice_engine_equals_direct_sum(scan, fset, aligned):
    pix = [scan.ticks[p] for p in _bright(scan)[:2]]
    o = aligned.origins[_bright(scan)[:2]]
    sub = FrequencySet(fset.fundamentals, fset.orders[::7], fset.frequencies[::7])
    a = probe_pixels(pix, sub, resolution_s=scan.q, window_s=scan.dwell_s, origins=o)
    b = probe_pixels(
        pix,
        sub,
        resolution_s=scan.q,
        window_s=scan.dwell_s,
        origins=o,
        engine=PixelEngine("direct"),
    )
    noise = np.sqrt(a.n_timestamps.max()) / scan.dwell_s
    assert np.abs(a.coefficients - b.coefficients).max() < 1e-6 * noise


def test_alignment_puts_pulse_peaks_within_time_of_flight(scan, fset, aligned, coefs):
    assert aligned.method == "sync+marker" and aligned.notes == []
    bright = _bright(scan)
    assert len(bright) >= 20
    tof = np.array([scan.tof_s(p) for p in bright])
    peaks = _peak_times(fset, coefs, bright)
    assert np.ptp(peaks) <= np.ptp(tof) + 0.5e-9
    assert np.abs(peaks - tof).max() < 0.1e-9  # each pulse where the simulator put it
    unaligned = probe_pixels(scan.ticks, fset, resolution_s=scan.q, window_s=scan.dwell_s)
    assert np.ptp(_peak_times(fset, unaligned, bright)) > 10e-9  # the test can fail


def test_device_clock_alignment_without_markers_matches_the_marker_alignment(scan, fset, coefs):
    # each pixel's start on the lab's clock (the simulated TDC's START_CLOCK), sync edges, no
    # marker: pulse 0 is the sync edge nearest pixel 0's start on that clock
    al = align_pixels(
        scan.n_pixels, scan.q, sync_hz=LASER, sync_ticks=scan.sync_ticks,
        start_ticks=scan.device_starts,
    )  # fmt: skip
    assert al.method == "sync+device-clock" and al.pulse_to_pulse.all()
    # common time 0 is one lab instant for every pixel, to half a laser period
    lab0 = [scan.lab_time(p, al.origins[p]) for p in range(scan.n_pixels)]
    assert max(lab0) == min(lab0)  # exact Fractions (measured: the same laser edge)
    dev = probe_pixels(
        scan.ticks, fset, resolution_s=scan.q, window_s=scan.dwell_s, origins=al.origins
    )
    bright = _bright(scan)
    tof = np.array([scan.tof_s(p) for p in bright])
    peaks = _peak_times(fset, dev, bright)
    marker_peaks = _peak_times(fset, coefs, bright)
    assert np.ptp(peaks) <= np.ptp(tof) + 0.5e-9  # the criterion
    assert np.abs(peaks - marker_peaks).max() <= 16e-12  # the same frame of 16 ps
    # the blades at 1 kfps against the analytic flux on the same timeline
    fan = _fan(scan)
    fr = frame_means(
        dev.offset[fan], fset.frequencies, dev.coefficients[fan], start_s=0, fps=1000,
        n_frames=9,
    )  # fmt: skip
    truth = []
    for p in fan:
        ff, t0 = scan.low_flux(p, al.origins[p])
        st = np.arange(9) / 1000
        truth.append(ff.frame_means(st, st + 1e-3, origin=t0))
    truth = np.array(truth).T
    rel = np.sqrt(np.mean((fr - truth) ** 2) / np.mean(truth**2))
    assert rel < 0.15, rel  # measured 0.099 (markers: 0.096), origins up to 0.58 s away


def test_blades_repeat_every_blade_period_at_1kfps(scan, fset, coefs, aligned):
    fan = _fan(scan)
    assert len(fan) >= 8

    def seq(start):
        return frame_means(
            coefs.offset[fan], fset.frequencies, coefs.coefficients[fan], start_s=start, fps=1000,
            n_frames=9,
        )  # fmt: skip

    def corr(a, b):
        return np.corrcoef(a.ravel(), b.ravel())[0, 1]

    a = seq(0)
    assert corr(a, seq(Fraction(1, 108))) > corr(a, seq(Fraction(1, 216))) + 0.5
    # against the analytic flux of the simulator
    truth = []
    for p in fan:
        ff, t0 = scan.low_flux(p, aligned.origins[p])
        st = np.arange(9) / 1000
        truth.append(ff.frame_means(st, st + 1e-3, origin=t0))
    truth = np.array(truth).T
    rel = np.sqrt(np.mean((a - truth) ** 2) / np.mean(truth**2))
    assert rel < 0.15  # measured 0.096 (≈2k photons per pixel; 0.097 with N/W as constant)


def test_mean_of_frames_over_the_dwell_is_the_dc_image(scan, fset, coefs, aligned):
    bright = _bright(scan)
    # each pixel's own (raw) dwell in common time: [−o, W − o), 108 Hz: 5.4 blade periods
    w = scan.dwell_ticks * scan.q
    means, naive = [], []
    for p in bright:
        start = -int(aligned.origins[p]) * scan.q
        for const, out in ((coefs.offset, means), (coefs.dc, naive)):
            fr = frame_means(
                const[[p]], fset.frequencies, coefs.coefficients[[p]], start_s=start,
                fps=100 / w, n_frames=100,
            )  # fmt: skip
            out.append(fr.mean())
    n_over_w = np.array([scan.ticks[p].size for p in bright]) / float(w)  # photons counted
    assert np.abs(np.array(means) / n_over_w - 1).max() < 0.02  # measured 2e-15
    # with N/W as the series' constant the truncated blade lines leak in (measured 6.3 %)
    assert np.abs(np.array(naive) / n_over_w - 1).max() > 0.03
    assert np.allclose(coefs.dc, [t.size / float(w) for t in scan.ticks])  # dc stays N/W


def test_window_means_are_exact_integrals():
    w = Fraction(1, 20)  # 50 ms
    f = np.array([0.0, 20e6, 108.0, -108.0, 1.0, 15e9 + 0.5, 1e-3])
    m = window_means(f, w)
    assert m[0] == 1 and m[1] == 0  # a whole number of cycles per dwell: exactly 0
    for fk, mk in zip(f[2:], m[2:]):
        x = Fraction(fk) * w  # (e^{2πix} − 1)/(2πix), x reduced exactly
        r = float(x - (x.numerator // x.denominator))
        ref = (np.exp(2j * np.pi * r) - 1) / (2j * np.pi * float(x))
        assert abs(mk - ref) < 1e-11  # the reference cancels at small x (≈ 1e-12 there)
    assert abs(m[-1] - 1) < 1e-3  # 1 mHz over 50 ms: almost constant
    # the offset does not depend on the origin the coefficients are referred to
    rng = np.random.default_rng(1)
    c = rng.normal(size=(3, f.size)) + 1j * rng.normal(size=(3, f.size))
    own = series_offset([1e3, 2e3, 3e3], f, c, window_s=w)
    o = np.array([0, 12_345, -987_654_321])
    from fluxprobe.probing.imaging import origin_rotation
    from fluxprobe.probing.phase import cycles_words

    hi, lo = cycles_words(f, Fraction(4, 10**12))
    moved = c * origin_rotation(o, hi, lo)
    got = series_offset(
        [1e3, 2e3, 3e3], f, moved, window_s=w, origins=o, resolution_s=Fraction(4, 10**12)
    )
    assert np.allclose(got, own, rtol=0, atol=1e-9)


def test_probing_beats_histogramming_at_250_gfps(scan, fset, coefs, aligned):
    bright = _bright(scan)
    start, n = Fraction(9, 10**9), 1000  # 4 ns around the pulses
    probed = frame_means(
        coefs.offset[bright], fset.frequencies, coefs.coefficients[bright], start_s=start,
        fps=250e9, n_frames=n,
    )  # fmt: skip
    truth = np.array([scan.true_frames(p, aligned.origins[p], start, 250e9, n) for p in bright]).T
    hist = histogram_frames(
        [scan.ticks[p] for p in bright], aligned.origins[bright], resolution_s=scan.q,
        window_s=scan.dwell_s, sync_hz=LASER, start_s=start, fps=250e9, n_frames=n,
    )  # fmt: skip

    def rel(x):
        return np.sqrt(np.mean((x - truth) ** 2) / np.mean(truth**2))

    assert rel(probed) < 0.3  # measured 0.216
    assert rel(hist) > 2 * rel(probed)  # measured 0.664


def test_frame_means_equal_flux_function_integrals():
    rng = np.random.default_rng(3)
    f = np.sort(rng.uniform(0, 15e9, 40))
    a = rng.uniform(0, 1e3, (2, 40))
    ph = rng.uniform(-3, 3, (2, 40))
    for start, fps in (("0.0731234", 250e9), ("0", 1000.0), ("-0.01", 3e7)):
        got = frame_means(
            [5e3, 6e3], f, a / 2 * np.exp(1j * ph), start_s=start, fps=fps, n_frames=16
        )
        for p in range(2):
            st = np.arange(16) / fps
            ref = FluxFunction(5e3 + 1e3 * p, f, a[p], ph[p]).frame_means(
                st, st + 1 / fps, origin=Fraction(start)
            )
            assert np.abs(got[:, p] - ref).max() < 1e-8 * 5e3


def test_histogram_frames_of_a_known_pattern():
    # one tick per period at phase 2/5 of a 20-tick period (Q = 1 s, f = 0.05 Hz)
    ticks = [np.arange(8, 2000, 20)]
    fr = histogram_frames(
        ticks, [0], resolution_s=1, window_s=2000, sync_hz=0.05, start_s=0, fps=1, n_frames=40,
        bin_s=1,
    )  # fmt: skip
    expect = np.zeros(40)
    expect[[8, 28]] = 100 / 2000 * 20  # 100 photons in one 1 s bin of 100 periods
    assert np.allclose(fr[:, 0], expect)


def test_alignment_without_markers_says_so():
    al = align_pixels(2, 4e-12, sync_hz=20e6, sync_ticks=[[100, 12600], [5000, 17500]])
    assert al.method == "sync"
    assert al.origins.tolist() == [100, 5000]
    assert any("no marker" in n for n in al.notes)
    none = align_pixels(2, 4e-12)
    assert none.method == "none" and none.origins.tolist() == [0, 0]
    # pulse 0 is the sync edge closest to the marker (period 12 500 ticks)
    al = align_pixels(
        1, 4e-12, sync_hz=20e6, sync_ticks=[[100]], marker_ticks=[[40_000]], marker_bits=[[1]]
    )
    assert al.origins.tolist() == [100 + 3 * 12_500]
    with pytest.raises(InputError):
        align_pixels(2, 4e-12, sync_ticks=[[1]])
    # a sync phase-locked to a common device clock: edges at 100 + n·12 500 on that clock;
    # pulse 0 is the edge nearest the reference instant (pixel 0's start, device tick 0)
    al = align_pixels(2, 4e-12, sync_hz=20e6, start_ticks=[0, 30_000], sync_ref_tick=100)
    assert al.origins.tolist() == [100, 100 - 30_000]  # both: device tick 100
    assert al.method == "sync+device-clock" and al.reference_tick == 0
    # the device clock alone: common time 0 is device tick R in every pixel, exactly
    al = align_pixels(3, 4e-12, start_ticks=[10**12, 5, 7 * 10**11], reference_tick=123)
    assert al.origins.tolist() == [123 - 10**12, 118, 123 - 7 * 10**11]
    assert al.method == "device-clock" and al.pulse_to_pulse.all()
    assert any("device clock alone" in n for n in al.notes)
    # markers win over the clock (the scene's own timeline); sync edges still snap
    al = align_pixels(
        1, 4e-12, sync_hz=20e6, sync_ticks=[[100]], start_ticks=[0], marker_ticks=[[40_000]],
        marker_bits=[[1]],
    )  # fmt: skip
    assert al.origins.tolist() == [100 + 3 * 12_500] and al.method == "sync+marker"


def test_tone_map():
    x = np.array([-1.0, 0.0, 0.25, 1.0, 4.0])
    assert np.allclose(tone_map(x, gamma=1.0), [0, 0, 1 / 16, 1 / 4, 1])
    assert np.allclose(tone_map(x, gamma=0.5, gain=4), [0, 0, 0.5, 1, 1])
    with pytest.raises(InputError):
        tone_map(x, norm=0)


def test_discovery_on_the_brightest_pixel_finds_laser_and_blades(scan):
    from fluxprobe.probing.plan import parse_band
    from fluxprobe.probing.stream import Stream

    p = int(np.argmax([t.size for t in scan.ticks]))
    st = Stream(scan.ticks[p], scan.q, scan.dwell_s)
    fs = discover_frequencies(
        [st], [p], bands=[parse_band("0:5000"), parse_band("0:2e8@0.002")],
        harmonic_max_hz=[15e9, 1e5], cross_orders=2,
    )  # fmt: skip
    laser, blades = fs.fundamentals
    # the 750th laser harmonic within 1/20 of a 1/W bin; the blade rate within 1/20 bin
    assert abs(laser - LASER) * 750 < 0.05 / scan.dwell_s
    assert abs(blades - BLADES) < 0.05 / scan.dwell_s
    assert fs.provenance["discovery"][0]["pixel"] == p
    assert fs.provenance["expansion"]["harmonics"][0] == 750


def test_a_slow_fundamental_does_not_explain_the_laser():
    from fluxprobe.probing.imaging.frequencies import _independent

    # found on the 151×91 fan scan's brightest pixel: blades 107.728 Hz (45 harmonics seen),
    # laser 19 999 999.65 Hz (10): the laser lies 10 Hz from 185 653 × 107.728 Hz
    fund = [(107.72791011257621, 45), (19999999.654462107, 10), (20000107.7, 9)]
    got = _independent(fund, 20.0, 2)
    assert got == [107.72791011257621, 19999999.654462107]  # the side-line comb is not new
