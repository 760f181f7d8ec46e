"""A daemon probe job on the OpenCL engine equals the same job on the NUFFT engine (issue 20).

Runs where an OpenCL runtime builds kernels (Debian's PoCL in CI); skips with the runtime's
own reason elsewhere.  Stated accuracies: the OpenCL ``float64`` direct sums agree with the
exact reference to 1e-9 of the noise level √M/W (tests/probing/test_opencl.py); the NUFFT
engine at ``eps`` is within ``eps·M/W`` plus finufft's floor.  Both are far below the
noise, so the two jobs must find the same lines, with amplitudes and phases equal to 1e-6
relative.
"""

from __future__ import annotations

import math

import pytest
from server_helpers import ThreadServer, make_tokens

import fluxprobe.probing.opencl as ocl
from fluxprobe.client.http import Client
from fluxprobe.errors import InputError


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    data = tmp_path_factory.mktemp("opencl-daemon")
    tokens = make_tokens(data)
    with ThreadServer(data) as srv:
        with Client(srv.url, tokens["operator"]) as op:
            acq = op.wait_acquisition(op.acquire(exposure_s=0.01).id, timeout_s=120)
        assert acq.state == "complete", acq
        srv.tokens, srv.acq = tokens, acq.dataset_id
        yield srv


def test_opencl_job_equals_the_nufft_job(lab):
    ok = ocl.available()
    if not ok:
        pytest.skip(f"no OpenCL device that builds kernels: {ok.reason}")
    with Client(lab.url, lab.tokens["analyst"]) as an:
        ids = {e: an.submit_job(lab.acq, bands=["0:2e4"], engine=e).id for e in ("opencl", "nufft")}
        done = {e: an.wait_job(j, timeout_s=300) for e, j in ids.items()}
    for e, job in done.items():
        assert job.state == "done", (e, job.error)
    cl, nu = done["opencl"].result, done["nufft"].result
    assert cl["n_timestamps"] == nu["n_timestamps"] > 1000
    assert cl["dc"] == pytest.approx(nu["dc"], rel=1e-12)
    fc = [c["frequency"] for c in cl["components"]]
    assert fc and fc == pytest.approx([c["frequency"] for c in nu["components"]], abs=1e-6)
    for a, b in zip(cl["components"], nu["components"]):
        assert a["amplitude"] == pytest.approx(b["amplitude"], rel=1e-6)
        assert abs(math.remainder(a["phase"] - b["phase"], 2 * math.pi)) < 1e-6


def test_opencl_job_on_a_device_that_cannot_be_used_is_refused(lab, monkeypatch):
    monkeypatch.setenv(ocl.DEVICE_ENV, "no-such-device-xyz")
    with Client(lab.url, lab.tokens["analyst"]) as an:
        with pytest.raises(InputError, match="no-such-device-xyz") as e:
            an.submit_job(lab.acq, bands=["0:2e4"], engine="opencl")
    assert e.value.status_code == 422 and "\n" not in str(e.value)
