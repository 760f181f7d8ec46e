"""The daemon on its default lab (the fan scene, with markers) runs the CLI's runs (issue 10).

Ground truth for the markers is the simulated lab's own marker events at the pixel
(``LabPhotonSource.markers``), with the 4 low tick bits that a PicoHarp T2 marker record
cannot carry cleared; for the daemon-versus-CLI comparison it is exact equality of the
two stores, since both are written by ``fluxprobe.lab`` from the same deterministic lab.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from server_helpers import ROOT, ThreadServer, make_tokens

from fluxprobe.storage import open_acquisition, open_scan

TICKS_PER_S = 250_000_000_000  # ticks of 4 ps


@pytest.fixture(scope="module")
def fan(tmp_path_factory):
    """A real daemon on the default simulated lab (lab_scene unset: the fan), unpaced."""
    data = tmp_path_factory.mktemp("fan-daemon")
    tokens = make_tokens(data)
    with ThreadServer(data, lab_scene=None) as srv:
        srv.tokens = tokens
        yield srv


@pytest.fixture
def op(fan):
    from fluxprobe.client.http import Client

    with Client(fan.url, fan.tokens["operator"]) as c:
        yield c


def _store(srv, ds_id: str) -> Path:
    return Path(srv.settings.data_dir) / "datasets" / f"{ds_id}.zarr"


def _cli(*args: str) -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    res = subprocess.run(
        [sys.executable, "-m", "fluxprobe.cli", *args],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
        env=env,
    )
    assert res.returncode == 0, res.stderr


def _lab_markers(x: float, y: float, exposure_s: float):
    from fluxprobe.drivers.sim_lab import LabPhotonSource
    from fluxprobe.probing.simulate.lab import lab_scene

    src = LabPhotonSource(lab_scene("fan"))
    src.set_position(x, y)
    mt, mb = src.markers(0, round(exposure_s * TICKS_PER_S))
    return mt & ~np.int64(0xF), mb


def test_fan_acquisitions_keep_each_lab_marker_once(fan, op):
    assert op.devices().tdc["lab_scene"] == "fan"
    for exposure in (0.1, 0.3):
        acq = op.wait_acquisition(op.acquire(exposure_s=exposure, position_deg=(2, 1)).id, 60)
        assert acq.state == "complete", acq.error
        r = open_acquisition(_store(fan, acq.dataset_id))
        assert r.complete and r.exposure_ticks == round(exposure * TICKS_PER_S)
        mt, mb = r.read_markers()
        want_t, want_b = _lab_markers(2.0, 1.0, exposure)
        assert want_t.size >= round(200 * exposure)  # 216 beam interruptions per second
        np.testing.assert_array_equal(mt, want_t)
        np.testing.assert_array_equal(mb, want_b)


def test_fan_scan_through_the_daemon_completes(fan, op):
    sc = op.wait_scan(op.scan(4, 3, 0.005, pattern="serpentine").id, 120)
    assert sc.state == "complete", sc.error
    rd = open_scan(_store(fan, sc.dataset_id))
    assert rd.complete and rd.pixels_done == 12 and rd.counts.sum() > 0
    assert rd.attrs["scene"]["lab"] == "fan" and rd.attrs["channels_kept"] == [1]


def test_daemon_and_cli_stores_are_identical(fan, op, tmp_path):
    acq = op.wait_acquisition(op.acquire(exposure_s=0.05, position_deg=(2, 1)).id, 60)
    assert acq.state == "complete", acq.error
    cli_acq = tmp_path / "cli.zarr"
    _cli("acquire", "--exposure", "0.05", "--fast", "--position", "2,1", "-o", str(cli_acq))
    d, c = open_acquisition(_store(fan, acq.dataset_id)), open_acquisition(cli_acq)
    assert d.n_records == c.n_records > 1000 and d.n_markers == c.n_markers > 5
    np.testing.assert_array_equal(d.read_ticks(), c.read_ticks())
    np.testing.assert_array_equal(d.read_channels(), c.read_channels())
    for a, b in zip(d.read_markers(), c.read_markers()):
        np.testing.assert_array_equal(a, b)
    assert d.exposure_ticks == c.exposure_ticks
    assert d.attrs["scene"] == c.attrs["scene"]

    sc = op.wait_scan(op.scan(3, 2, 0.004).id, 120)
    assert sc.state == "complete", sc.error
    cli_scan = tmp_path / "scan.zarr"
    _cli("scan", "--nx", "3", "--ny", "2", "--dwell", "0.004", "--fast", "-q", "-o", str(cli_scan))
    d, c = open_scan(_store(fan, sc.dataset_id)), open_scan(cli_scan)
    np.testing.assert_array_equal(d.counts, c.counts)
    np.testing.assert_array_equal(d.positions, c.positions)
    assert d.has_markers and c.has_markers
    for i in range(6):
        np.testing.assert_array_equal(d.pixel_ticks(i), c.pixel_ticks(i))
        for a, b in zip(d.pixel_markers(i), c.pixel_markers(i)):
            np.testing.assert_array_equal(a, b)
        assert d.pixel_markers(i)[0].size >= 40  # 10 kHz laser sync x 4 ms, and the fan's
