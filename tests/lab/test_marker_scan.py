"""Marker-timed scans: the galvo controller's pixel markers on the TDC put every pixel on
one clock, on a TDC that keeps none across measurements (a PicoHarp behind PHLib).

End to end: the reference firmware (``drivers/firmware`` under CPython, pins stubbed)
serves the real host driver on a pty; its marker pins are cabled to the marker inputs of
a simulated PicoHarp that STALLs START_CLOCK, read through pyusb by the USB backend; the
scan is stored and its alignment read back.  Ground truth: the ticks the simulated device
encoded for the pulses it received, and the photon source's own (deterministic) photons.
"""

from __future__ import annotations

import numpy as np
import pytest

from fluxprobe.errors import InputError
from fluxprobe.lab import Lab, ScanRequest, StoreOptions, run_scan
from fluxprobe.storage import grid_positions, open_scan
from fluxprobe.storage.imaging import scan_alignment
from tests.drivers.firmware_harness import load_firmware, serve_on_pty

PIXEL_IN, LINE_IN = 4, 2  # TDC marker inputs M4 (bit 8) and M2 (bit 2)
NX, NY, DWELL_S = 3, 2, 0.01
X_RANGE, Y_RANGE = (-2.0, 2.0), (-1.0, 1.0)


def _lab_config(port: str) -> dict:
    return {
        "tdc": {"kind": "simulated", "paced": True, "free_running_clock": False},
        "galvo": {"kind": "serial", "port": port, "timeout_s": 2.0},  # a loaded host
        "lab_scene": "tones",
        "scan_markers": {"pixel_input": PIXEL_IN, "line_input": LINE_IN, "timeout_s": 0.5},
    }


def _cable(fw, device) -> None:
    """The firmware's marker pins to the TDC's marker inputs (a pulse on both: one edge)."""
    to_bit = {
        fw.hw.PIXEL_MARKER_PIN: 1 << (PIXEL_IN - 1),
        fw.hw.LINE_MARKER_PIN: 1 << (LINE_IN - 1),
    }

    def on_rise(pins: set[int]) -> None:
        bits = sum(to_bit[p] for p in pins if p in to_bit)
        if bits:
            device.pulse_marker(bits)

    fw.bus.on_rise = on_rise


def test_firmware_marked_scan_through_the_usb_backend_is_aligned(tmp_path) -> None:
    path = tmp_path / "scan.zarr"
    with load_firmware(real_clock=True) as fw, serve_on_pty(fw) as port:
        with Lab(_lab_config(port)) as lab:
            device = lab.tdc.device
            _cable(fw, device)
            result = run_scan(
                lab, path, ScanRequest(NX, NY, DWELL_S, x_range=X_RANGE, y_range=Y_RANGE)
            )
            assert lab.tdc.start_tick is None  # the device kept no clock across measurements
            marks = list(device.marker_log)
            source = lab.source
            dac = fw.dac_outputs()
            pulses = fw.marker_pulses()
    assert result.state == "complete", result.error
    # the controller marked every pixel, lines at the first pixel of each row
    assert [b for _, b in pulses] == [3, 1, 1, 3, 1, 1]
    px_bit, ln_bit = 1 << (PIXEL_IN - 1), 1 << (LINE_IN - 1)
    want_starts = [t for t, b in marks if b & px_bit]
    assert [bool(b & ln_bit) for t, b in marks if b & px_bit] == [True, False, False] * NY
    rd = open_scan(path)
    assert rd.complete and rd.attrs["pixel_timing"]["source"] == "tdc-markers"
    assert rd.attrs["pixel_timing"]["pixel_marker_input"] == "M4"
    assert rd.start_clock == "device"
    np.testing.assert_array_equal(rd.device_start_ticks, want_starts)  # to the tick
    timing = [e for e in rd.attrs["events"] if e["kind"] == "marker_timing"]
    assert timing[0]["detail"] == {"pixels": NX * NY, "line_markers": NY, "rows": NY}
    # each pixel holds exactly the source's photons of its window (channel 1, the SPAD)
    d = int(rd.attrs["dwell_ticks"])
    for i, s in enumerate(want_starts):
        truth, ch = source.photons(s, s + d)
        np.testing.assert_array_equal(rd.pixel_ticks(i), truth[ch == 1] - s)
        mt, mc = rd.pixel_markers(i)  # the controller's own records are consumed
        assert not (mc.astype(int) & (px_bit | ln_bit)).any()
    # aligned from the markers: pixel p's tick 0 is device time s_p, common time 0 is s_0
    al = scan_alignment(rd)
    assert al.method == "device-clock"
    np.testing.assert_array_equal(al.origins, want_starts[0] - np.asarray(want_starts))
    assert any("pixel markers (TDC marker input M4)" in n for n in al.notes)
    # and the DAC put every pixel's angles on the galvo inputs (one code = 3.8e-4 deg)
    pos = grid_positions(NX, NY, "raster", X_RANGE, Y_RANGE)
    lsb = 20.0 / 65536 / 0.8
    got = np.array([[(a - 32768) * lsb, (b - 32768) * lsb] for _, a, b in dac[-NX * NY :]])
    assert np.abs(got - pos).max() <= lsb / 2 + 1e-12


def test_no_marker_cable_is_a_one_line_timeout(tmp_path) -> None:
    with load_firmware(real_clock=True) as fw, serve_on_pty(fw) as port:
        with Lab(_lab_config(port)) as lab:  # the marker cable is not plugged in
            result = run_scan(
                lab,
                tmp_path / "s.zarr",
                ScanRequest(2, 1, DWELL_S, x_range=X_RANGE, y_range=(0.0, 0.0)),
            )
    assert result.state == "failed" and result.fault == "device_timeout"
    assert "pixel 0: no pixel marker on TDC marker input M4 within" in result.error
    assert "\n" not in result.error


def test_simulated_lab_with_markers_is_on_one_clock(tmp_path) -> None:
    """The simulated galvo pulses the simulated TDC's marker inputs the same way."""
    cfg = {
        "tdc": {"paced": True, "free_running_clock": False},
        "lab_scene": "fan",
        "scan_markers": {"pixel_input": PIXEL_IN, "line_input": LINE_IN},
    }
    path = tmp_path / "fan.zarr"
    with Lab(cfg) as lab:
        result = run_scan(lab, path, ScanRequest(2, 2, DWELL_S))
        marks = [t for t, b in lab.tdc.device.marker_log if b & (1 << (PIXEL_IN - 1))]
    assert result.state == "complete", result.error
    rd = open_scan(path)
    np.testing.assert_array_equal(rd.device_start_ticks, marks)
    # one measurement across positions: the lab's clock is the TDC's at every position
    assert rd.attrs["scene"]["start_phase"] == "continuous"
    assert scan_alignment(rd).method == "device-clock"
    # the fan's chopper (M1) and divided sync (M3) stay with the pixels; M2 and M4 are
    # the controller's cable
    codes = np.concatenate([rd.pixel_markers(i)[1] for i in range(4)])
    assert set(np.unique(codes).tolist()) <= {1, 4}


@pytest.mark.parametrize(
    ("cfg", "match"),
    [
        ({"scan_markers": {"pixel_input": 2, "line_input": 2}}, "share input M2"),
        ({"scan_markers": {"pixel_input": 5}}, "pixel_input"),
        (
            {
                "scan_markers": {"pixel_input": 4},
                "tdc_settings": {"marker_enabled": [True, True, True, False]},
            },
            "pixel_input is M4, which tdc_settings.marker_enabled turns off",
        ),
    ],
)
def test_bad_marker_wiring_is_one_line(cfg, match) -> None:
    from fluxprobe.lab import parse_lab_config

    with pytest.raises(InputError, match=match) as info:
        parse_lab_config(cfg)
    assert "\n" not in str(info.value)


def test_unpaced_simulation_is_refused() -> None:
    with pytest.raises(InputError, match="need it paced"):
        Lab({"tdc": {"paced": False}, "scan_markers": {"pixel_input": 4}}, need_galvo=False)


def test_resume_on_a_clockless_tdc_breaks_the_timeline_honestly(tmp_path) -> None:
    """A resumed marker-timed scan is a new measurement; where the TDC keeps no clock its
    pixels cannot share the first run's timeline: host-clock starts, and the store says so."""
    base = {
        "tdc": {"paced": True, "free_running_clock": False},
        "lab_scene": "fan",
        "scan_markers": {"pixel_input": PIXEL_IN, "line_input": LINE_IN},
    }
    path = tmp_path / "r.zarr"
    with Lab({**base, "faults": {"galvo_silent_after_moves": 2}}) as lab:
        first = run_scan(lab, path, ScanRequest(2, 2, DWELL_S))
    assert first.state == "failed" and first.pixels_done == 2
    assert open_scan(path).start_clock == "device"  # the first run alone: one clock
    with Lab(base) as lab:
        again = run_scan(lab, path, ScanRequest(2, 2, DWELL_S), StoreOptions(resume=True))
    assert again.state == "complete", again.error
    rd = open_scan(path)
    assert rd.start_clock == "host" and rd.device_start_ticks is None
    assert {"kind": "timeline_break", "pixel": 2} in [
        {"kind": e["kind"], **e["detail"]}
        for e in rd.attrs["events"]
        if e["kind"] == "timeline_break"
    ]
    al = scan_alignment(rd)
    assert any("restarted the TDC's clock" in n for n in al.notes)
