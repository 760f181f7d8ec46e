"""The simulated lab behind the drivers: position-dependent, chunking-independent photons."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fluxprobe.drivers import PhotonSource, connect_galvo, connect_tdc
from fluxprobe.drivers.sim_lab import LabPhotonSource
from fluxprobe.errors import InputError
from fluxprobe.probing.simulate.lab import lab_scene

MS = 250_000_000  # ticks per millisecond at 4 ps


def test_photons_do_not_depend_on_query_chunking():
    src = LabPhotonSource(lab_scene("fan"), position=(1.0, 0.5))
    assert isinstance(src, PhotonSource)
    whole, ch = src.photons(0, 40 * MS)
    assert whole.size > 1000 and np.all(np.diff(whole) >= 0) and np.all(ch == 1)
    edges = np.unique(np.r_[0, np.random.default_rng(1).integers(0, 40 * MS, 25), 40 * MS])
    fresh = LabPhotonSource(lab_scene("fan"), position=(1.0, 0.5))
    parts = [fresh.photons(int(a), int(b))[0] for a, b in zip(edges[:-1], edges[1:])]
    assert np.array_equal(np.concatenate(parts), whole)


def test_position_selects_the_flux_and_is_deterministic():
    lab = lab_scene("fan")
    src = LabPhotonSource(lab)
    dur = 50 * MS
    rates = {}
    for pos in [(2.0, 1.0), (-5.0, 0.0), (0.0, 3.9)]:  # fan disc, left panel, off the scene
        src.set_position(*pos)
        n = src.photons(0, dur)[0].size
        mean = src.expected_rate_cps() * 0.05
        # Poisson-ish count (dead time only lowers the variance): 4.5 σ, p < 1e-5
        assert abs(n - mean) < 4.5 * math.sqrt(mean) + 3, (pos, n, mean)
        rates[pos] = n
    assert rates[(0.0, 3.9)] < 0.1 * rates[(-5.0, 0.0)]
    src.set_position(2.0, 1.0)
    again = src.photons(0, dur)[0]
    assert again.size == rates[(2.0, 1.0)]
    other_seed = lab_scene("fan", seed=9)
    assert not np.array_equal(
        LabPhotonSource(other_seed, position=(2.0, 1.0)).photons(0, dur)[0][:50], again[:50]
    )


def test_fan_markers_follow_the_chopped_beam():
    src = LabPhotonSource(lab_scene("fan"), start_phase="aligned")
    t_all, bits_all = src.markers(0, 1000 * MS)
    assert set(bits_all.tolist()) == {1, 2, 4}
    sync = t_all[bits_all == 4]  # the 20 MHz laser's sync divided by 2000: 10 kHz, lab time 0
    assert np.array_equal(sync, np.arange(10000, dtype=np.int64) * 25_000_000)
    blade = bits_all != 4
    t, bits = t_all[blade], bits_all[blade]
    assert abs(t.size - 216) <= 1  # two blades × 54 Hz × (on, off)
    assert np.all(bits[1:] != bits[:-1])  # interrupted and restored alternate
    on = t[bits == 1] * 4e-12
    assert np.allclose(np.diff(on), 1 / 108.0, atol=1e-11)
    # chunked queries give the same markers
    t2 = np.concatenate([src.markers(a, a + 100 * MS)[0] for a in range(0, 1000 * MS, 100 * MS)])
    assert np.array_equal(t_all, t2)


def test_bottle_markers_at_mains_periods_and_bulb_flickers():
    src = LabPhotonSource(lab_scene("bottle"), position=(4.5, 0.0), start_phase="aligned")
    t, bits = src.markers(0, 500 * MS)
    assert np.count_nonzero(bits == 4) == 5000  # the laser sync, divided to 10 kHz
    t, bits = t[bits != 4], bits[bits != 4]
    assert abs(t.size - 30) <= 1 and set(bits.tolist()) == {1}
    ticks, _ = src.photons(0, 500 * MS)
    # 120 Hz flicker: probing at 120 Hz finds a line of relative amplitude ~0.3
    ph = np.exp(-2j * np.pi * ((ticks * 4) % 10**12) * 1e-12 * 120.0)
    rel = 2 * abs(ph.mean())
    assert 0.15 < rel < 0.5


def test_simulated_tdc_on_the_lab_through_pyusb():
    src = LabPhotonSource(lab_scene("fan"), position=(-5.0, 0.0))
    tdc = connect_tdc({"kind": "simulated", "paced": False}, source=src)
    try:
        events, stats = tdc.acquire(0.02)
    finally:
        tdc.close()
    assert stats.complete
    expect, _ = LabPhotonSource(lab_scene("fan"), position=(-5.0, 0.0)).photons(0, 20 * MS)
    assert np.array_equal(events.ticks[events.channels == 1], expect)


def test_connect_tdc_by_lab_scene_name():
    tdc = connect_tdc({"kind": "simulated", "paced": False, "lab_scene": "bottle"})
    try:
        assert isinstance(tdc.device.source, LabPhotonSource)
        assert tdc.device.source.lab.name == "bottle"
    finally:
        tdc.close()


def test_simulated_galvo_points_the_lab_before_reporting_settled():
    src = LabPhotonSource(lab_scene("fan"))
    galvo = connect_galvo(listener=src.set_position)
    try:
        for x, y in [(1.25, -0.5), (-4.0, 3.0), (0.0, 0.0)]:
            galvo.move_and_settle(x, y)
            # no wait: "settled" implies the listener has already run
            assert src.position == pytest.approx((x, y), abs=1e-4)
    finally:
        galvo.close()


def test_bad_arguments():
    with pytest.raises(InputError):
        LabPhotonSource(object())
    with pytest.raises(InputError, match="start_phase"):
        LabPhotonSource(lab_scene("fan"), start_phase="sometimes")
    with pytest.raises(InputError, match="finite"):
        LabPhotonSource(lab_scene("fan")).set_position(float("nan"), 0.0)
