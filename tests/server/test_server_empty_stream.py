"""The daemon's probe job on a measurement without photons (issue 25, item 6).

A real daemon (uvicorn on loopback, its Dask engine), a real multipart upload of an empty
``.npy`` with its exposure, real probe jobs: the job's answer is what ``fluxprobe probe``
gives the same stream (:func:`fluxprobe.probing.pipeline.run_probe`): dc = 0 exactly (no
photon: N/W = 0), no components, and its warning line.
"""

from __future__ import annotations

import numpy as np
import pytest
from server_helpers import ThreadServer, make_tokens

from fluxprobe.client.http import Client
from fluxprobe.errors import InputError

EXPOSURE_S = 0.01


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    data = tmp_path_factory.mktemp("empty-daemon")
    tokens = make_tokens(data)
    with ThreadServer(data, devices_enabled=False) as srv:
        srv.tokens = tokens
        yield srv


@pytest.fixture(scope="module")
def analyst(lab):
    with Client(lab.url, lab.tokens["analyst"]) as c:
        yield c


@pytest.fixture(scope="module")
def dark(analyst, tmp_path_factory):
    f = tmp_path_factory.mktemp("npy") / "dark.npy"
    np.save(f, np.zeros(0, np.int64))
    return analyst.upload_dataset(f, resolution_s="4e-12", exposure_s=EXPOSURE_S)


def test_an_empty_upload_with_its_exposure_is_a_dataset(dark):
    assert dark.n_records == 0 and dark.complete
    assert dark.exposure_s == pytest.approx(EXPOSURE_S)


@pytest.mark.parametrize(
    "plan",
    [{"fmax_hz": 1e6}, {"bands": ["0:1e5"]}, {"frequencies_hz": [1e3, 2e3]}],
    ids=["adaptive", "bands", "frequencies"],
)
def test_probe_job_on_no_photons_is_dc_zero_with_a_warning(analyst, dark, plan):
    job = analyst.wait_job(analyst.submit_job(dark.id, **plan).id, timeout_s=120)
    assert job.state == "done", job.error
    r = job.result
    assert r["dc"] == 0.0 and r["components"] == [] and r["n_timestamps"] == 0
    assert r["exposure"] == pytest.approx(EXPOSURE_S)
    assert r["warnings"] == [
        f"no photons in the {EXPOSURE_S:g} s exposure: dc = 0, no components (nothing was probed)"
    ]


def test_an_empty_upload_without_an_exposure_is_422(analyst, tmp_path):
    f = tmp_path / "dark.npy"
    np.save(f, np.zeros(0, np.int64))
    with pytest.raises(InputError, match="give its exposure") as e:
        analyst.upload_dataset(f, resolution_s="4e-12")
    assert e.value.status_code == 422 and "\n" not in str(e.value)
