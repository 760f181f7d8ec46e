"""The PHLib ctypes backend against a fake libph300.so built from fake_phlib.c."""

from __future__ import annotations

import ctypes

import numpy as np
import pytest

from fluxprobe.drivers.tdc_phlib import PhlibTdc, find_phlib
from fluxprobe.errors import DeviceDisconnected, DeviceError

WRAP = 210698240
NPHOT = 5000


def fake_truth() -> tuple[np.ndarray, np.ndarray]:
    """The stream fake_phlib.c encodes, computed independently of any decoder."""
    i = np.arange(NPHOT, dtype=np.int64)
    ticks = i * 100000 + (i * 7919) % 1000
    chans = np.where(i % 3 == 0, 0, 1).astype(np.uint8)
    return ticks, chans


def hooks(path) -> ctypes.CDLL:
    lib = ctypes.CDLL(str(path))  # same handle as the driver's: shares the fake's state
    lib.FAKE_SetScenario.argtypes = [ctypes.c_int]
    return lib


def calls(lib: ctypes.CDLL) -> list[str]:
    buf = ctypes.create_string_buffer(4096)
    lib.FAKE_GetLog(buf, 4096)
    return [c for c in buf.value.decode().split(";") if c]


def read_all(tdc: PhlibTdc) -> list:
    batches = [tdc.read_events(timeout_s=0.5)]
    while not batches[-1].finished:
        batches.append(tdc.read_events(timeout_s=0.5))
    return batches


def test_full_acquisition_decodes_the_fake_stream(fake_phlib) -> None:
    lib = hooks(fake_phlib["new"])
    lib.FAKE_SetScenario(0)
    calls(lib)
    tdc = PhlibTdc(library_path=fake_phlib["new"])
    tdc.connect()
    assert tdc.library_version == "3.0" and tdc.device_serial == "FAKE0001"
    tdc.configure(
        {"binning": 1, "sync_divider": 2, "cfd_level_mV": (120, 90), "cfd_zero_cross_mV": (7, 8)}
    )
    assert tdc.bin_resolution_s == pytest.approx(8e-12) and tdc.resolution_s == pytest.approx(4e-12)
    events, stats = tdc.acquire(1.0)
    ticks, chans = fake_truth()
    assert np.array_equal(events.ticks, ticks) and np.array_equal(events.channels, chans)
    assert stats.overflows == ticks[-1] // WRAP == 2
    assert events.marker_ticks.tolist() == [
        (ticks[100] & ~0xF)
    ] and events.marker_bits.tolist() == [2]
    assert stats.complete and stats.records_read == NPHOT + 3
    tdc.close()
    assert calls(lib) == [
        "OpenDevice 1",
        "Initialize 2",
        "Calibrate",
        "SetSyncDiv 2",
        "SetInputCFD 0 120 7",
        "SetInputCFD 1 90 8",
        "SetBinning 1",
        "SetMarkerEdges 1 1 1 1",
        "SetMarkerEnable 1 1 1 1",
        "StartMeas 1000",
        "StopMeas",
        "CloseDevice",
    ]


def test_old_library_uses_the_2x_cfd_setters(fake_phlib) -> None:
    lib = hooks(fake_phlib["old"])
    calls(lib)
    tdc = PhlibTdc(library_path=fake_phlib["old"], device_index=1)
    tdc.connect()
    tdc.configure({"cfd_level_mV": (50, 60), "cfd_zero_cross_mV": (3, 4)})
    tdc.close()
    log = calls(lib)
    assert "SetCFDLevel 0 50" in log and "SetCFDZeroCross 1 4" in log
    assert not any(c.startswith("SetInputCFD") for c in log)


def test_marker_inputs_are_configured_and_their_records_read(fake_phlib) -> None:
    lib = hooks(fake_phlib["new"])
    lib.FAKE_SetScenario(0)
    with PhlibTdc(library_path=fake_phlib["new"]) as tdc:
        tdc.connect()
        calls(lib)
        tdc.configure({"marker_rising": (True, False, True, True)})
        assert calls(lib)[-2:] == ["SetMarkerEdges 1 0 1 1", "SetMarkerEnable 1 1 1 1"]
        events, _ = tdc.acquire(1.0)
        ticks, _ = fake_truth()
        # the M2 record of the fake stream (bits 0x2), its time to 16 ticks
        assert events.marker_bits.tolist() == [2]
        assert events.marker_ticks.tolist() == [ticks[100] & ~0xF]
        assert events.time_reached_ticks == ticks[-1]  # the last record proves the time
        tdc.configure({"marker_enabled": (True, False, True, True)})
        assert "SetMarkerEnable 1 0 1 1" in calls(lib)
        events, _ = tdc.acquire(1.0)
        assert events.marker_ticks.size == 0  # M2 disabled: no marker record
    lib_old = hooks(fake_phlib["old"])
    calls(lib_old)
    with PhlibTdc(library_path=fake_phlib["old"]) as tdc:
        tdc.connect()
        tdc.configure({})
        assert "SetMarkerEdges 1 1 1 1" in calls(lib_old)
        with pytest.raises(DeviceError, match="cannot disable marker inputs"):
            tdc.configure({"marker_enabled": (True, False, True, True)})


def test_channel_enable_is_applied_by_the_driver(fake_phlib) -> None:
    hooks(fake_phlib["new"]).FAKE_SetScenario(0)
    with PhlibTdc(library_path=fake_phlib["new"]) as tdc:
        tdc.connect()
        tdc.configure({"channels_enabled": (False, True)})
        events, _ = tdc.acquire(1.0)
    ticks, chans = fake_truth()
    assert np.array_equal(events.ticks, ticks[chans == 1])


def test_fifo_full_flag_is_reported_and_marks_the_loss_inexact(fake_phlib) -> None:
    lib = hooks(fake_phlib["new"])
    lib.FAKE_SetScenario(1)
    try:
        with PhlibTdc(library_path=fake_phlib["new"]) as tdc:
            tdc.connect()
            tdc.start(1.0)
            batches = read_all(tdc)
            stats = tdc.stop()
    finally:
        lib.FAKE_SetScenario(0)
    assert sum(b.fifo_overrun for b in batches) == 1
    assert stats.fifo_overruns == 1 and not stats.loss_exact and not stats.complete
    assert stats.records_read == NPHOT + 3 - 500


def test_usb_failure_inside_phlib_is_a_disconnect_after_delivery(fake_phlib) -> None:
    lib = hooks(fake_phlib["new"])
    lib.FAKE_SetScenario(2)
    try:
        tdc = PhlibTdc(library_path=fake_phlib["new"])
        tdc.connect()
        tdc.start(1.0)
        got = []
        with pytest.raises(
            DeviceDisconnected, match="ERROR_USB_BULKRD_FAIL.*2500 records received"
        ) as info:
            while True:
                got.append(tdc.read_events(timeout_s=0.5))
        tdc.stop()
        tdc.close()
    finally:
        lib.FAKE_SetScenario(0)
    assert sum(b.records for b in got) == 2500 == info.value.records_received
    ticks, _ = fake_truth()
    delivered = np.concatenate([b.ticks for b in got])
    assert np.array_equal(delivered, ticks[: delivered.size])


def test_missing_library_and_device_errors(fake_phlib, tmp_path) -> None:
    with pytest.raises(DeviceError, match="PHLib not found at"):
        find_phlib(tmp_path / "nope.so")
    with pytest.raises(DeviceError, match="could be opened"):
        PhlibTdc(library_path=fake_phlib["new"], serial="OTHER").connect()
    with pytest.raises(DeviceError, match="could be opened"):
        PhlibTdc(library_path=fake_phlib["new"], device_index=0).connect()
    tdc = PhlibTdc(library_path=fake_phlib["new"])
    with pytest.raises(DeviceError, match="not connected"):
        tdc.configure()
    not_a_lib = tmp_path / "libph300.so"
    not_a_lib.write_text("not an ELF")
    with pytest.raises(DeviceError, match="cannot load PHLib"):
        PhlibTdc(library_path=not_a_lib).connect()
