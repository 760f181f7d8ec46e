"""Real PicoQuant files (``../shared/data/real``): physically possible components, low bands
that do not swing far below zero, adaptive plans that hold (issue 11, items 2 and 3).

A non-negative flux has every Fourier amplitude ≤ 2·dc; before issue 11 the fitter returned
anti-phase pairs closer than 1/W at up to 300× dc on these files.  The two HydraHarp files
are steady pulsed sources with slow intensity fluctuations, so their low band must not
swing below −0.25·dc; the PicoHarp trace is a blinking emitter (intensity jumps, Fano ≈ 29)
and the MicroTime file a bead image (bursts), not steady, whose low band must still not
go far below zero (the same −0.25·dc is asserted, as measured; nothing stronger is proved).
Skipped when the folder is absent.  The MicroTime file stopped after 10.556 s of the 21 s
it was set to; the exposure is taken from ptufile's acquisition time here.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np
import pytest

from fluxprobe.probing.adaptive import AdaptivePlan, adaptive_fluxrec
from fluxprobe.probing.plan import BandSpec
from fluxprobe.probing.scan import fluxrec
from fluxprobe.probing.stream import Stream
from tests.probing.shown_flux_checks import sampled

REAL = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "real"
PT3 = "picoharp300_single_emitter_trace1.pt3"


def _stream(name: str):
    if not REAL.is_dir():
        pytest.skip(f"real data folder {REAL} not present")
    import ptufile

    from fluxprobe.storage import read_ptu

    logging.getLogger("ptufile").setLevel(logging.ERROR)
    d = read_ptu(REAL / name)
    s = d.to_stream()
    if name.endswith(".ptu"):
        with ptufile.PtuFile(REAL / name) as f:
            measured = float(f.acquisition_time)
        if abs(measured - s.exposure_s) > 0.01 * measured:
            # the last photon may lie a few ns past the rounded acquisition time
            last = float((int(s.ticks[-1]) + 1) * d.resolution)
            s = Stream(s.ticks, d.resolution, max(measured, last))
    return d, s


def _amplitudes_ok(res, dc):
    amps = np.array([c.amplitude for _, c in res.components])
    assert amps.size > 0
    assert amps.max() <= 2.0 * dc, f"component at {amps.max() / dc:.2f}·dc"


@pytest.mark.parametrize(
    ("name", "fmax"), [("hydraharp_v10_t3.ptu", 5.0), ("hydraharp_v20_t3.ptu", 10.0)]
)
def test_steady_sources_low_band_is_physical(name, fmax):
    _, s = _stream(name)
    res = fluxrec(s, [BandSpec(0.0, fmax)])
    dc = res.dc
    _amplitudes_ok(res, dc)
    y = sampled(res.flux_function(), s.exposure_s, 50_001)[1]
    assert y.min() > -0.25 * dc, f"low band swings to {y.min() / dc:.2f}·dc"
    assert all(b["max_condition"] <= 100.0 for b in res.band_stats)


LOW_BAND_FILES = [
    "hydraharp_v10_t3.ptu",
    "hydraharp_v20_t3.ptu",
    PT3,
    "microtime200_hh400_beads_t3_image.ptu",
]


@pytest.mark.parametrize("name", LOW_BAND_FILES, ids=["v10", "v20", "pt3", "microtime"])
def test_low_band_to_100_hz_stays_above_minus_a_quarter_of_dc(name):
    """The issue's 0–100 Hz band: the reconstructed low band, evaluated every 0.5 ms (a
    tenth of its 5 ms resolution) over the whole exposure, stays above −0.25·dc on the
    steady sources (measured minima −0.17·dc v10, −0.10·dc v20) and on the blinking emitter
    and the bead image, whose photon counts drop to ~0 (−0.22·dc PT3, −0.07·dc MicroTime;
    the plain Fourier sum rang to −0.5·dc): the Fejér-weighted continuum of
    :mod:`probing.lowband`, a bound measured, not proved, for its thresholded sum.  No
    component above 2·dc and no Gram system worse than the fitter's bound."""
    _, s = _stream(name)
    fmax = 100.0
    res = fluxrec(s, [BandSpec(0.0, fmax)])
    dc = res.dc
    _amplitudes_ok(res, dc)
    assert all(b["max_condition"] <= 100.0 for b in res.band_stats)
    y = sampled(res.flux_function(), s.exposure_s, math.ceil(s.exposure_s * 20 * fmax) + 1)[1]
    assert y.min() > -0.25 * dc, f"low band swings to {y.min() / dc:.2f}·dc"
    assert np.mean(y) == pytest.approx(dc, rel=0.02)


@pytest.mark.parametrize(
    ("name", "bands"),
    [
        (PT3, "laser"),
        (PT3, [BandSpec(0.0, 1.0)]),
        ("microtime200_hh400_beads_t3_image.ptu", [BandSpec(0.0, 10.0)]),
    ],
    ids=["pt3-laser-lines", "pt3-low", "microtime-low"],
)
def test_no_component_above_twice_dc(name, bands):
    d, s = _stream(name)
    if bands == "laser":
        f0 = float(1 / d.sync_period)
        bands = [BandSpec(k * f0 - 2.0, k * f0 + 2.0) for k in (1, 3)]
    res = fluxrec(s, bands)
    _amplitudes_ok(res, res.dc)


def _fundamentals_hold(rep, w, fmax):
    for fu in rep["fundamentals"]:
        assert fu["frequency"] >= 4.0 / w, fu  # twice the 2/W matching tolerance
        assert fu["highest_harmonic_seen"] * fu["frequency"] <= fmax * (1 + 1e-9), fu


def test_adaptive_pt3_keeps_the_laser_harmonics_a_narrow_band_finds():
    d, s = _stream(PT3)
    f0 = float(1 / d.sync_period)
    fmax = 4e8
    ad = adaptive_fluxrec(s, fmax, AdaptivePlan(coarse_window_s=0.06, low_max=1e6))
    rep = ad.engine["adaptive"]
    _fundamentals_hold(rep, s.exposure_s, fmax)
    af = np.array([c.frequency for _, c in ad.components])
    for k in (3, 5):
        narrow = fluxrec(s, [BandSpec(k * f0 - 1.0, k * f0 + 1.0)])
        assert narrow.scans[0].n_detected > 0
        lines = [c for _, c in narrow.components if c.kind == "line"]
        assert lines, f"harmonic {k}: no line in the narrow band"
        f = max(lines, key=lambda c: c.energy).frequency  # the harmonic itself
        assert abs(f - k * f0) < 0.1
        assert np.min(np.abs(af - f)) < 1.0 / s.exposure_s, f"harmonic {k} lost"
    _amplitudes_ok(ad, ad.dc)


def test_adaptive_hydraharp_has_no_sub_resolution_fundamentals():
    _, s = _stream("hydraharp_v10_t3.ptu")
    fmax = 1e8
    ad = adaptive_fluxrec(s, fmax, AdaptivePlan(coarse_window_s=0.05, low_max=1e6))
    rep = ad.engine["adaptive"]
    _fundamentals_hold(rep, s.exposure_s, fmax)
    assert any(abs(fu["frequency"] - 2.5e6) < 1.0 for fu in rep["fundamentals"])
    _amplitudes_ok(ad, ad.dc)


def test_adaptive_fan_scan_pixel_of_a_tenth_of_a_second():
    from fluxprobe.probing.simulate import simulate
    from fluxprobe.probing.simulate.lab import lab_scene

    s = simulate(lab_scene("fan").pixel_scene(0.0, 0.0, exposure_s=0.1))
    w, fmax = s.exposure_s, 1e9
    ad = adaptive_fluxrec(s, fmax)
    rep = ad.engine["adaptive"]
    _fundamentals_hold(rep, w, fmax)
    assert any(abs(fu["frequency"] - 2e7) < 1.0 for fu in rep["fundamentals"])
    # what an exhaustive narrow band around the laser's 3rd harmonic detects is kept, as far
    # as the plan promises: the harmonic and its fan sidebands n·f_laser ± m·f_fan, |m| ≤ 2
    # (cross_orders; farther sidebands are found only above the coarse threshold)
    narrow = fluxrec(s, [BandSpec(6e7 - 2e3, 6e7 + 2e3)])
    thr = narrow.band_stats[0]["threshold_energy"]
    af = np.array([c.frequency for _, c in ad.components])
    strong = [
        c.frequency
        for _, c in narrow.components
        if c.energy >= 1.5 * thr and abs(c.frequency - 6e7) < 2.5 * 108
    ]
    assert len(strong) >= 3
    for f in strong:
        assert np.min(np.abs(af - f)) < 1.0 / w, f"{f} Hz lost"
    _amplitudes_ok(ad, ad.dc)


@pytest.mark.parametrize("name", LOW_BAND_FILES, ids=["v10", "v20", "pt3", "microtime"])
def test_windowed_band_is_refused_or_physical(name):
    """``probe FILE --band 0:1000 --band 1000:1e6@0.01``: the leading 10 ms holds 31 (v10,
    at 3152/s), 2 (MicroTime: the scan starts dark) and 38 (PT3: the emitter starts at
    4·dc; it reported a false-alarm line at 4.4·dc) photons, too few for a CFAR threshold
    below the dc (39 needed): refused with one line naming the window that would do;
    v20 (78 photons) runs and every component stays ≤ 2·dc of the flux it describes
    (the smaller of the stream's and its band's window's dc)."""
    from fluxprobe.errors import PlanError
    from fluxprobe.probing.pipeline import ProbeRequest, run_probe

    _, s = _stream(name)
    req = ProbeRequest.build(bands=["0:1000", "1000:1e6@0.01"])
    if name != "hydraharp_v20_t3.ptu":
        with pytest.raises(PlanError, match=r"1000:1e\+06@0\.01: its 0\.01 s window holds"):
            run_probe(s, req)
        return
    out = run_probe(s, req)
    dc = out["dc"]
    for c in out["components"]:
        b = out["bands"][c["band"]]
        bound = 2.0 * min(dc, b["n_timestamps"] / b["window"])
        assert c["amplitude"] <= bound, (c, bound / 2)
