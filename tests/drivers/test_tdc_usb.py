"""The pyusb TDC driver against the simulated PicoHarp, through the real pyusb code path."""

from __future__ import annotations

import time

import numpy as np
import pytest
import usb.core
import usb.util

from fluxprobe.drivers import ArraySource, PoissonSource, SimulatedPicoHarp, SimulatedUsbBackend
from fluxprobe.drivers import picoharp_protocol as php
from fluxprobe.drivers.tdc_usb import UsbTdc
from fluxprobe.errors import DeviceError, InputError

RES_S = 4e-12


def make(source, **kw) -> tuple[UsbTdc, SimulatedPicoHarp]:
    dev = SimulatedPicoHarp(source, **kw)
    tdc = UsbTdc(backend=SimulatedUsbBackend(dev))
    tdc.connect()
    return tdc, dev


def test_pyusb_sees_the_simulated_picoharp() -> None:
    dev = SimulatedPicoHarp(PoissonSource(1e3), serial="SIM42")
    found = usb.core.find(backend=SimulatedUsbBackend(dev), idVendor=0x0E0D, idProduct=0x0003)
    assert found is not None
    assert (found.idVendor, found.idProduct) == (php.VENDOR_ID, php.PRODUCT_ID)
    assert found.serial_number == "SIM42"
    assert found.manufacturer == "PicoQuant GmbH"
    intf = found[0][(0, 0)]
    (ep,) = intf.endpoints()
    assert ep.bEndpointAddress == 0x82
    assert usb.util.endpoint_type(ep.bmAttributes) == usb.util.ENDPOINT_TYPE_BULK
    assert usb.util.endpoint_direction(ep.bEndpointAddress) == usb.util.ENDPOINT_IN
    usb.util.dispose_resources(found)


def test_discovery_by_serial_and_absent_device() -> None:
    a = SimulatedPicoHarp(PoissonSource(1e3), serial="A")
    b = SimulatedPicoHarp(PoissonSource(1e3), serial="B", address=8)
    tdc = UsbTdc(backend=SimulatedUsbBackend(a, b), serial="B")
    tdc.connect()
    assert tdc._dev.address == 8
    tdc.close()
    with pytest.raises(DeviceError, match="no TDC with USB id 0e0d:0003 with serial C found"):
        UsbTdc(backend=SimulatedUsbBackend(a, b), serial="C").connect()
    with pytest.raises(DeviceError, match="no TDC with USB id 0e0d:0003 found"):
        UsbTdc(backend=SimulatedUsbBackend()).connect()


def test_device_not_speaking_the_protocol_points_to_phlib() -> None:
    class RealPicoHarp(SimulatedPicoHarp):  # answers nothing it does not know: STALL
        def control_in(self, request, length):
            raise usb.core.USBError("Pipe error", -9, 32)

    tdc = UsbTdc(backend=SimulatedUsbBackend(RealPicoHarp(PoissonSource(1.0))))
    with pytest.raises(
        DeviceError, match="does not speak the fluxprobe TDC protocol.*kind='phlib'"
    ):
        tdc.connect()


def test_configure_round_trips_and_validates_at_the_door() -> None:
    tdc, dev = make(PoissonSource(1e3))
    s = tdc.configure(
        {"binning": 2, "sync_divider": 4, "cfd_level_mV": (150, 80), "cfd_zero_cross_mV": (5, 12)}
    )
    assert dev.settings == php.DeviceSettingsWire(2, 4, 0b11, (150, 80), (5, 12))
    assert s.sync_divider == 4 and tdc.resolution_s == pytest.approx(RES_S)
    with pytest.raises(InputError, match=r"cfd_level_mV: .*900 mV not in 0..800"):
        tdc.configure({"cfd_level_mV": (900, 100)})
    with pytest.raises(InputError, match="sync_divider"):
        tdc.configure({"sync_divider": 9})
    with pytest.raises(InputError, match="bogus"):
        tdc.configure({"bogus": 1})
    assert dev.settings.sync_divider == 4  # nothing bad was sent
    with pytest.raises(InputError, match="acquisition_time_s"):
        tdc.start(0.0)
    tdc.close()


def test_read_before_start_is_an_error() -> None:
    tdc, _ = make(PoissonSource(1e3))
    with pytest.raises(DeviceError, match="before start"):
        tdc.read_events()


def test_acceptance_1s_at_1mcps_unpaced_loses_nothing() -> None:
    src = PoissonSource(1e6, RES_S, seed=2024)
    tdc, dev = make(PoissonSource(1e6, RES_S, seed=2024), paced=False)
    t0 = time.perf_counter()
    events, stats = tdc.acquire(1.0)
    elapsed_s = time.perf_counter() - t0
    truth, truth_ch = src.photons(0, round(1.0 / RES_S))
    assert stats.complete and stats.records_lost == 0 and stats.fifo_overruns == 0
    assert events.ticks.size == truth.size
    assert np.array_equal(events.ticks, truth)
    assert np.array_equal(events.channels, truth_ch)
    assert stats.overflows == (round(1.0 / RES_S) - 1) // php.T2_WRAPAROUND
    assert stats.records_read == dev.records_produced == truth.size + stats.overflows
    print(f"\nunpaced pyusb path: {stats.records_read / elapsed_s:.3g} records/s")


def test_paced_short_run_is_real_time_and_complete() -> None:
    src = PoissonSource(1e6, RES_S, seed=7)
    tdc, dev = make(PoissonSource(1e6, RES_S, seed=7), paced=True)
    t0 = time.perf_counter()
    events, stats = tdc.acquire(0.2)
    elapsed_s = time.perf_counter() - t0
    truth, _ = src.photons(0, round(0.2 / RES_S))
    assert 0.19 <= elapsed_s < 2.0  # the device produced records as wall-clock time passed
    assert stats.complete
    assert np.array_equal(events.ticks, truth)


def test_channel_enable_and_sync_divider_act_on_the_stream() -> None:
    ticks = np.arange(0, 30_000, 10, dtype=np.int64)
    chans = (np.arange(ticks.size) % 2).astype(np.uint8)  # alternate sync (0) / detector (1)
    tdc, _ = make(ArraySource(ticks, chans, RES_S), paced=False)
    tdc.configure({"sync_divider": 3})
    ev, stats = tdc.acquire(0.001)
    sync = ticks[chans == 0]
    assert np.array_equal(ev.ticks[ev.channels == 0], sync[::3])
    assert np.array_equal(ev.ticks[ev.channels == 1], ticks[chans == 1])
    tdc.configure({"channels_enabled": (False, True)})
    ev, _ = tdc.acquire(0.001)
    assert np.array_equal(ev.ticks, ticks[chans == 1]) and stats.complete


def test_stop_mid_run_then_drain_keeps_every_record() -> None:
    src = PoissonSource(5e5, RES_S, seed=9)
    tdc, dev = make(PoissonSource(5e5, RES_S, seed=9), paced=False)
    tdc.start(10.0)
    first = tdc.read_events()
    tdc.stop()
    rest = []
    while True:
        b = tdc.read_events(timeout_s=0.2)
        rest.append(b)
        if b.finished:
            break
    got = np.concatenate([first.ticks, *[b.ticks for b in rest]])
    truth, _ = src.photons(0, dev.now_tick)
    assert np.array_equal(got, truth)
    assert tdc.stats.finished and tdc.stats.records_lost == 0
    assert tdc.read_events().finished  # later reads return nothing


def test_read_timeout_returns_an_empty_batch_when_idle() -> None:
    # 1 ns ticks: the T2 counter wraps after 0.21 s, so a dark detector sends nothing before
    tdc, _ = make(ArraySource(np.empty(0, np.int64), resolution_s=1e-9), paced=True)
    tdc.start(1.0)
    t0 = time.perf_counter()
    b = tdc.read_events(timeout_s=0.05)
    waited_s = time.perf_counter() - t0
    assert b.records == 0 and b.ticks.size == 0 and not b.finished
    assert 0.04 <= waited_s < 0.5
    tdc.stop()
    tdc.close()
    tdc.close()  # idempotent


class _MarkedSource(PoissonSource):
    """Poisson photons plus external markers every 1.37 ms (bits alternating 1, 2)."""

    def markers(self, a: int, b: int):
        period = round(1.37e-3 / RES_S)
        k0 = -(-a // period)
        t = np.arange(k0, (b - 1) // period + 1, dtype=np.int64) * period + 7
        t = t[(t >= a) & (t < b)]
        return t, (1 + (t // period) % 2).astype(np.uint8)


def test_markers_travel_as_t2_marker_records() -> None:
    src = _MarkedSource(2e5, RES_S, seed=7)
    tdc, dev = make(_MarkedSource(2e5, RES_S, seed=7), paced=False)
    events, stats = tdc.acquire(0.1)
    n = round(0.1 / RES_S)
    mt, mb = src.markers(0, n)
    truth, _ = src.photons(0, n)
    assert stats.complete and stats.records_lost == 0
    assert np.array_equal(events.ticks, truth)  # photons untouched by the markers
    assert mt.size == 73
    assert np.array_equal(events.marker_ticks, mt & ~np.int64(0xF))  # low 4 bits: the mask
    assert np.array_equal(events.marker_bits, mb)


def test_start_clock_runs_free_across_measurements_or_is_none() -> None:
    # no lab clock in the source: measurements follow one another on the device clock
    tdc, dev = make(PoissonSource(1e5, resolution_s=RES_S), paced=False)
    assert tdc.start_tick is None
    tdc.acquire(0.002)
    first = tdc.start_tick
    tdc.acquire(0.003)
    assert first == 0 and tdc.start_tick == round(0.002 / RES_S)  # the first one's last tick
    tdc.close()

    class NoFreeClock(SimulatedPicoHarp):  # a device without START_CLOCK: STALL
        def control_in(self, request, length):
            if request == php.REQ_START_CLOCK:
                raise usb.core.USBError("Pipe error", -9, 32)
            return super().control_in(request, length)

    tdc = UsbTdc(backend=SimulatedUsbBackend(NoFreeClock(PoissonSource(1e5, resolution_s=RES_S))))
    tdc.connect()
    tdc.acquire(0.001)
    assert tdc.start_tick is None  # only the host clock dates it
    tdc.close()


def test_marker_inputs_through_configure_and_the_clockless_device() -> None:
    """The CONFIGURE marker byte reaches the device (disabled inputs record nothing), the
    marker-input pulses come back as marker records at the device time of the pulse, and a
    device without a free-running clock leaves ``start_tick`` None."""
    from fluxprobe.drivers import EventBatch

    tdc, dev = make(PoissonSource(2e5, RES_S, seed=1), paced=False, free_running_clock=False)
    tdc.configure({"marker_enabled": (True, True, True, False), "marker_rising": (True,) * 4})
    assert dev.settings.markers == 0b1000 and dev.settings.marker_mask == 0b0111
    tdc.configure({"marker_rising": (False, True, True, True)})
    assert dev.settings.markers == 0b0001_0000  # M1 on the falling edge, all enabled

    def pulsed_run() -> tuple[EventBatch, int]:
        tdc.start(5.0)
        got = [tdc.read_events(timeout_s=0.2)]
        at = dev.now_tick  # unpaced: the pulse lands at the device time produced so far
        dev.pulse_marker(0b1010)  # M2 and M4 together
        while not got[-1].finished:
            got.append(tdc.read_events(timeout_s=0.2))
        tdc.stop()
        return EventBatch.concatenate(got, tdc.resolution_s), at

    batch, at = pulsed_run()
    assert tdc.start_tick is None  # START_CLOCK stalled: no timeline across measurements
    assert 0 < at < int(5.0 / RES_S)
    assert batch.marker_bits.tolist() == [0b1010]
    assert batch.marker_ticks.tolist() == [at & ~0xF] == [t for t, _ in dev.marker_log]
    assert batch.time_reached_ticks >= int(batch.ticks[-1])
    tdc.configure({"marker_enabled": (True, False, True, False)})
    batch, _ = pulsed_run()
    assert batch.marker_ticks.size == 0 and dev.marker_log == []  # both inputs disabled
    tdc.close()
