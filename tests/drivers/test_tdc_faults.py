"""TDC faults through the pyusb path: disconnect mid-stream and FIFO overruns."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from fluxprobe.drivers import EventBatch, PoissonSource, SimulatedPicoHarp, SimulatedUsbBackend
from fluxprobe.drivers.tdc_usb import UsbTdc
from fluxprobe.errors import DeviceDisconnected, DeviceTimeout

RES_S = 4e-12


def make(source, **kw) -> tuple[UsbTdc, SimulatedPicoHarp]:
    dev = SimulatedPicoHarp(source, **kw)
    tdc = UsbTdc(backend=SimulatedUsbBackend(dev))
    tdc.connect()
    return tdc, dev


def read_until_error(tdc: UsbTdc) -> tuple[list[EventBatch], DeviceDisconnected]:
    batches = []
    while True:
        try:
            batches.append(tdc.read_events(timeout_s=0.5))
        except DeviceDisconnected as exc:
            return batches, exc
        assert not batches[-1].finished, "the acquisition ended before the disconnect"


def test_disconnect_mid_stream_delivers_everything_received_and_counts_the_loss() -> None:
    src = PoissonSource(1e6, RES_S, seed=1)
    tdc, dev = make(
        PoissonSource(1e6, RES_S, seed=1), paced=False, disconnect_after_records=300_000
    )
    tdc.start(2.0)
    batches, exc = read_until_error(tdc)
    got = np.concatenate([b.ticks for b in batches])
    # every record the device sent was delivered, in order, before the error
    assert sum(b.records for b in batches) == dev.records_sent == 300_000
    truth, _ = src.photons(0, dev.now_tick)
    assert np.array_equal(got, truth[: got.size])
    # the loss is what the device produced and never sent
    assert exc.records_received == 300_000
    assert exc.records_lost == dev.records_produced - dev.records_sent > 0
    assert tdc.stats.disconnected and not tdc.stats.complete and not tdc.stats.loss_exact
    msg = str(exc)
    assert "\n" not in msg and "disconnected" in msg and "300000 records received" in msg
    assert f"{exc.records_lost} records lost" in msg
    assert isinstance(exc.__cause__, Exception)  # raise ... from the USBError
    assert exc.__cause__.errno == 19
    # afterwards: the same error, and stop/close do not raise
    with pytest.raises(DeviceDisconnected):
        tdc.read_events()
    tdc.stop()
    tdc.close()


def test_unplug_during_a_paced_stream() -> None:
    src = PoissonSource(5e5, RES_S, seed=4)
    tdc, dev = make(PoissonSource(5e5, RES_S, seed=4), paced=True)
    tdc.start(5.0)
    timer = threading.Timer(0.1, dev.unplug)
    timer.start()
    try:
        batches, exc = read_until_error(tdc)
    finally:
        timer.cancel()
    got = np.concatenate([b.ticks for b in batches])
    truth, _ = src.photons(0, dev.now_tick)
    assert sum(b.records for b in batches) == dev.records_sent
    assert np.array_equal(got, truth[: got.size])
    assert got.size > 10_000  # it was streaming for ~0.1 s
    assert 0 <= exc.records_lost <= dev.records_produced - dev.records_sent


def test_acquire_hands_over_partial_events_with_the_error() -> None:
    tdc, dev = make(PoissonSource(1e6, RES_S, seed=2), paced=False, disconnect_after_records=1000)
    with pytest.raises(DeviceDisconnected) as info:
        tdc.acquire(1.0)
    assert info.value.events.records == 1000 == dev.records_sent


def test_fifo_overrun_is_reported_and_every_lost_record_counted() -> None:
    src = PoissonSource(1e6, RES_S, seed=3)
    tdc, dev = make(PoissonSource(1e6, RES_S, seed=3), paced=False, fifo_capacity_records=1 << 16)
    tdc.start(1.0)
    batches = [tdc.read_events()]
    dev.stall_host(0.3)  # the host stops reading for 0.3 s of device time
    while not batches[-1].finished:
        batches.append(tdc.read_events(timeout_s=0.5))
    stats = tdc.stop()
    over = [b for b in batches if b.fifo_overrun]
    assert len(over) == 1 and over[0].records_lost > 200_000
    assert stats.fifo_overruns == 1 and not stats.complete
    assert stats.records_lost == dev.records_lost == sum(b.records_lost for b in batches)
    assert stats.records_read + stats.records_lost == dev.records_produced
    got = np.concatenate([b.ticks for b in batches])
    truth, _ = src.photons(0, round(1.0 / RES_S))
    # what arrived is a subset of the true stream, with true times (overflows were kept)
    assert np.isin(got, truth).all() and np.all(np.diff(got) >= 0)
    assert truth.size - got.size == stats.records_lost


def test_paced_overrun_when_the_host_falls_behind() -> None:
    src = PoissonSource(1e6, RES_S, seed=8)
    tdc, dev = make(PoissonSource(1e6, RES_S, seed=8), paced=True, fifo_capacity_records=4096)
    tdc.start(0.2)
    threading.Event().wait(0.05)  # a busy host: 50k records arrive, 4096 fit
    batches = [tdc.read_events(timeout_s=0.5)]
    while not batches[-1].finished:
        batches.append(tdc.read_events(timeout_s=0.5))
    stats = tdc.stop()
    assert batches[0].fifo_overrun and stats.records_lost > 30_000
    assert stats.records_read + stats.records_lost == dev.records_produced
    got = np.concatenate([b.ticks for b in batches])
    truth, _ = src.photons(0, round(0.2 / RES_S))
    assert truth.size - got.size == stats.records_lost


def test_acquire_times_out_and_stops_the_device() -> None:
    tdc, dev = make(PoissonSource(1e5, RES_S, seed=5), paced=True)
    with pytest.raises(DeviceTimeout, match="did not finish within 0.1 s") as info:
        tdc.acquire(5.0, timeout_s=0.1)
    assert not dev.active  # stopped
    assert info.value.events.records == tdc.stats.records_read > 0
