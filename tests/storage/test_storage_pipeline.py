"""probe_dataset: a request on an acquisition, a scan (every pixel or chosen ones), a file."""

from __future__ import annotations

import numpy as np
import pytest

from fluxprobe.errors import InputError
from fluxprobe.probing.pipeline import ProbeRequest, run_probe
from fluxprobe.probing.simulate import scene_from_dict, simulate
from fluxprobe.storage import AcquisitionWriter, ScanWriter, open_scan, read_results
from fluxprobe.storage.pipeline import Selection, probe_dataset, write_probe_results

Q = 4e-12


def _tone(seed, exposure_s=0.004):
    return simulate(
        scene_from_dict(
            {
                "exposure_s": exposure_s,
                "seed": seed,
                "sources": [
                    {
                        "type": "sinusoids",
                        "dc_cps": 2e6,
                        "tones": [{"frequency_hz": 5000.0, "amplitude_cps": 1.5e6}],
                    }
                ],
            }
        )
    )


@pytest.fixture(scope="module")
def scan_store(tmp_path_factory):
    """A 3 x 1 scan: a bright pixel, a dark one (no photons), a bright one."""
    path = tmp_path_factory.mktemp("pipe") / "scan.zarr"
    w = ScanWriter(path, 3, 1, Q, 0.004)
    for i, seed in enumerate((1, None, 2)):
        w.write_pixel(i, [] if seed is None else _tone(seed).ticks)
    w.close()
    return path


def test_every_pixel_of_a_scan_gets_the_single_stream_answer(scan_store):
    req = ProbeRequest.build(fmax_hz=2e4)
    calls = []
    res = probe_dataset(scan_store, req, progress=lambda d, t: calls.append((d, t)))
    assert res.is_scan and res.pixels == [0, 1, 2] and res.answer["nx"] == 3
    scan = open_scan(scan_store)
    for i in (0, 2):  # exactly what run_probe gives the pixel's stream
        alone = run_probe(scan.pixel_stream(i), req)
        got = res.results[i]
        assert [c["frequency"] for c in got["components"]] == [
            c["frequency"] for c in alone["components"]
        ]
        assert any(abs(c["frequency"] - 5000.0) < 200 for c in got["components"])
    dark = res.results[1]
    assert dark["n_timestamps"] == 0 and dark["dc"] == 0.0 and dark["components"] == []
    dones = [d for d, _ in calls]
    assert dones == sorted(dones) and calls[-1][0] == calls[-1][1]
    # pixels with different numbers of bands (own plan each, a dark one has none)
    assert len({len(r["bands"]) for r in res.results}) > 1
    store = write_probe_results(scan_store.parent / "res.zarr", res, {"input": "scan"})
    back = read_results(store)
    assert back.attrs["nx"] == 3 and back.n_bands is None
    for i in range(3):
        assert len(back.pixel(i)["bands"]) == len(res.results[i]["bands"])
        assert back.dc[i] == res.results[i]["dc"]


def test_chosen_pixels_and_bad_selections(scan_store, tmp_path):
    req = ProbeRequest.build(bands=["4000:6000"])
    res = probe_dataset(scan_store, req, Selection(pixels=[2]))
    assert res.pixels == [2] and len(res.results) == 1
    with pytest.raises(InputError, match="pixel 3 not acquired"):
        probe_dataset(scan_store, req, Selection(pixels=[3]))
    with pytest.raises(InputError, match="drop channel"):
        probe_dataset(scan_store, req, Selection(channel=1))
    acq = tmp_path / "acq.zarr"
    s = _tone(5)
    w = AcquisitionWriter(acq, Q)
    w.append(s.ticks, np.ones(s.n, np.uint8), exposure_ticks=s.exposure_ticks)
    w.close()
    with pytest.raises(InputError, match="drop pixels"):
        probe_dataset(acq, req, Selection(pixels=[0]))
    one = probe_dataset(acq, req, Selection(channel=1))
    assert not one.is_scan and one.answer is one.results[0]
