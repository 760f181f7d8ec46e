"""One lab config for the CLI and the daemon, and the lab's runs on the simulated lab."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fluxprobe.errors import InputError
from fluxprobe.lab import (
    AcquisitionRequest,
    Lab,
    LabConfig,
    RunControl,
    ScanRequest,
    load_lab_config,
    run_acquisition,
    run_scan,
)
from fluxprobe.storage import open_acquisition, open_scan


def test_no_config_is_the_simulated_fan_lab(tmp_path):
    cfg = load_lab_config(None)
    assert cfg == LabConfig() and cfg.simulated_tdc and cfg.simulated_galvo
    assert cfg.scene == "fan"
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    assert load_lab_config(empty) == cfg


def test_the_same_file_configures_the_cli_and_the_daemon(tmp_path):
    from fluxprobe.server.devices import lab_config
    from fluxprobe.server.settings import load_settings

    path = tmp_path / "lab.json"
    sections = {
        "tdc": {"paced": False, "fifo_capacity_records": 4096},
        "galvo": {"timeout_s": 0.2},
        "tdc_settings": {"sync_divider": 2},
        "faults": {"galvo_silent_after_moves": 7},
        "lab_scene": "bottle",
    }
    path.write_text(json.dumps(sections))
    cli = load_lab_config(path)
    daemon = lab_config(load_settings(config_file=path, data_dir=str(tmp_path / "d")))
    assert daemon == cli.with_overrides(paced=True)  # the daemon's sim_paced default
    assert cli.scene == "bottle" and cli.tdc.fifo_capacity_records == 4096
    assert cli.tdc_settings.sync_divider == 2 and cli.faults.galvo_silent_after_moves == 7


@pytest.mark.parametrize(
    "data,match",
    [
        ({"tdcs": {}}, "unknown section"),
        ({"tdc": {"kind": "usb"}, "faults": {"usb_disconnect_after_records": 3}}, "simulated"),
        ({"faults": {"galvo_silent_after_moves": -1}}, "faults.galvo_silent_after_moves"),
        ({"tdc_settings": {"sync_divider": 99}}, "tdc_settings.sync_divider"),
    ],
)
def test_bad_configs_are_one_line(tmp_path, data, match):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(InputError, match=match) as info:
        load_lab_config(path)
    assert "\n" not in str(info.value)


def test_scene_and_fast_apply_to_the_simulated_tdc_only():
    real = LabConfig.model_validate({"tdc": {"kind": "phlib"}})
    with pytest.raises(InputError, match="--scene applies to the simulated lab only"):
        real.with_overrides(scene="fan")
    with pytest.raises(InputError, match="--fast"):
        real.with_overrides(paced=False)


def test_stopped_acquisition_is_whole_and_paused_scan_resumes(tmp_path):
    """A stop keeps a shorter but complete store; a pause holds a scan between pixels."""
    import threading

    cfg = LabConfig.model_validate({"tdc": {"paced": False}, "lab_scene": "tones"})
    with Lab(cfg) as lab:
        ctl = RunControl()
        seen = []

        def progress(p):
            seen.append(p.photons)
            if p.photons > 20000:
                ctl.stop()

        res = run_acquisition(
            lab,
            tmp_path / "a.zarr",
            AcquisitionRequest(2.0),
            control=ctl,
            on_progress=progress,
            progress_interval_s=0,
        )
        r = open_acquisition(tmp_path / "a.zarr")
        assert res.state == "stopped" and r.complete and r.n_records == res.photons
        assert 20000 < res.photons and r.exposure_s < 1.0  # 400 kcps: well before 2 s

        ctl = RunControl()
        ctl.pause()
        states = []

        def on_state(state, i):
            states.append((state, i))
            if state == "paused":  # resumed from another thread, once the scan waits
                threading.Timer(0.05, ctl.resume).start()

        res = run_scan(
            lab, tmp_path / "s.zarr", ScanRequest(2, 2, 0.002), control=ctl, on_state=on_state
        )
        assert res.state == "complete"
        assert states == [("running", 0), ("paused", 0), ("running", 0)]
        rd = open_scan(tmp_path / "s.zarr")
        assert rd.complete and np.array_equal(rd.counts, [rd.pixel_ticks(i).size for i in range(4)])


def test_scan_pixels_keep_the_lab_markers_and_their_start_times(tmp_path):
    """Every pixel keeps its marker records (ground truth: the simulated lab's marker
    events at that position, low 4 bits cleared as in a T2 marker record) and the host
    clock at its start; plain zarr reads them with the per-pixel offsets."""
    import time

    import zarr

    from fluxprobe.drivers.sim_lab import LabPhotonSource
    from fluxprobe.probing.simulate.lab import lab_scene

    t0 = time.time_ns()
    with Lab({"tdc": {"paced": False}}) as lab:  # the fan
        res = run_scan(lab, tmp_path / "s.zarr", ScanRequest(3, 2, 0.004, pattern="serpentine"))
    t1 = time.time_ns()
    assert res.state == "complete"
    rd = open_scan(tmp_path / "s.zarr")
    assert rd.has_markers and res.markers == int(rd.attrs["n_markers"])
    truth = LabPhotonSource(lab_scene("fan"))
    starts = []
    for i in range(6):
        truth.set_position(*rd.positions[i])
        want_t, want_b = truth.markers(0, rd.dwell_ticks)
        mt, mb = rd.pixel_markers(i)
        np.testing.assert_array_equal(mt, want_t & ~np.int64(0xF))
        np.testing.assert_array_equal(mb, want_b)
        assert np.count_nonzero(mb == 4) == 40  # 10 kHz laser sync x 4 ms
        starts.append(rd.pixel_start_ns(i))
    assert t0 <= starts[0] and all(a < b for a, b in zip(starts, starts[1:])) and starts[-1] < t1
    assert rd.pixel_start_tick(0) == 0
    assert rd.pixel_start_tick(5) == round((starts[5] - starts[0]) * 250)  # 4 ps = 1/250 ns
    g = zarr.open_group(str(tmp_path / "s.zarr"), mode="r")
    off = g["marker_offsets"][:]
    t3, c3 = rd.pixel_markers(3)
    assert np.array_equal(g["markers/ticks"][off[3] : off[4]], t3)
    assert np.array_equal(g["markers/channels"][off[3] : off[4]], c3)


def test_simulated_scan_records_each_pixel_start_on_the_device_clock(tmp_path):
    """The simulated TDC's free-running clock is the lab's: a pixel's start plus its marker
    ticks are lab times, so the 10 kHz sync markers (bit 4, lab times k·1e-4 s) land on the
    k·25e6-tick grid; the host clock would be ~1 ms off."""
    cfg = LabConfig.model_validate({"tdc": {"paced": False}})
    with Lab(cfg) as lab:
        res = run_scan(lab, tmp_path / "s.zarr", ScanRequest(3, 2, 0.003))
        truth = []
        for x, y in open_scan(tmp_path / "s.zarr").positions:  # the simulator's own origins
            lab.source.set_position(x, y)
            truth.append(lab.source.lab_origin_s() / lab.source._q)
    assert res.state == "complete"
    rd = open_scan(tmp_path / "s.zarr")
    assert rd.attrs["start_clock"] == "device" and rd.start_clock == "device"
    starts = rd.device_start_ticks
    assert starts.tolist() == truth and len(set(truth)) == 6
    period = 25_000_000  # 1e-4 s in 4 ps ticks
    n_sync = 0
    for i in range(rd.n_pixels):
        t, c = rd.pixel_markers(i)
        dev = starts[i] + t[c == 4]
        n_sync += dev.size
        # T2 markers lose their 4 low tick bits: within 16 ticks below the lab's grid
        err = (dev + 15) % period - 15
        assert np.all((err > -16) & (err <= 0)), err
    assert n_sync >= 6 * 29
    # no sync records (code 0), blade markers: the device clock aligns every pixel exactly
    from fluxprobe.storage.imaging import scan_alignment

    al = scan_alignment(rd)
    assert al.method == "device-clock" and al.origins.tolist() == (starts[0] - starts).tolist()
