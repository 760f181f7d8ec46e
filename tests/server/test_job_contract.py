"""Typed jobs (issue 21, item 4): one model per kind, a discriminated union in the OpenAPI
document, and a document that says what the daemon checks.

The requests contract fuzzing found refused while schema-valid (TDC channels above 4,
galvo targets beyond the simulated galvo's +-10 degrees, a colour filter on a scene without
colour data, render ``gains`` without ``rgb_image_job_ids``) are schema-invalid now — the
document, validated here with jsonschema, refuses them as the daemon does — and their
neighbours inside the bounds are accepted.  One real daemon (``conftest.lab``, the tones
scene).
"""

from __future__ import annotations

import json

import jsonschema
import numpy as np
import pytest
from server_helpers import wait_until

from fluxprobe.client.http import Client
from fluxprobe.contract import JobEstimate, JobPublic
from fluxprobe.contract_jobs import ImageJob, JobCreate, ProbeJob, RenderJob, RgbRenderJob
from fluxprobe.errors import InputError

API = "/api/v1"


@pytest.fixture(scope="module")
def doc(lab):
    return lab.http.get(lab.url + "/openapi.json", timeout=30).json()


@pytest.fixture(scope="module")
def acq(lab):
    """A complete 5 ms acquisition of the tones scene."""
    with Client(lab.url, lab.tokens["admin"]) as op:  # the lease holder of BOUNDED
        a = op.wait_acquisition(op.acquire(exposure_s=0.005).id, timeout_s=120)
    assert a.state == "complete", a
    return a.dataset_id


def _valid(doc, method: str, path: str, body) -> bool:
    """Whether ``body`` is valid against the document's request schema of the operation."""
    op = doc["paths"][API + path][method.lower()]
    schema = op["requestBody"]["content"]["application/json"]["schema"]
    return jsonschema.Draft202012Validator({**schema, "components": doc["components"]}).is_valid(
        body
    )


def test_jobs_are_a_discriminated_union_in_the_document(doc):
    schemas = doc["components"]["schemas"]
    job = schemas["JobCreate"]
    refs = [v["$ref"].rsplit("/", 1)[-1] for v in job["oneOf"]]
    assert refs == ["ProbeJob", "ImageJob", "RenderJobCreate"]
    assert job["discriminator"]["propertyName"] == "kind"
    assert {k: v.rsplit("/", 1)[-1] for k, v in job["discriminator"]["mapping"].items()} == {
        "probe": "ProbeJob",
        "image": "ImageJob",
        "render": "RenderJobCreate",
    }
    renders = [v["$ref"].rsplit("/", 1)[-1] for v in schemas["RenderJobCreate"]["oneOf"]]
    assert renders == ["RenderJob", "RgbRenderJob"]
    for name in ("ProbeJob", "ImageJob", "RenderJob", "RgbRenderJob"):
        assert schemas[name]["additionalProperties"] is False, name
    # each kind carries its own fields only
    assert "gains" not in schemas["RenderJob"]["properties"]
    assert "gains" in schemas["RgbRenderJob"]["properties"]
    assert "fps" not in schemas["ProbeJob"]["properties"]
    assert "pixels" not in schemas["ImageJob"]["properties"]
    assert schemas["RgbRenderJob"]["required"] == ["kind", "rgb_image_job_ids"]
    for op in ("/jobs", "/jobs/estimate"):
        body = doc["paths"][API + op]["post"]["requestBody"]["content"]["application/json"]
        assert body["schema"]["$ref"].endswith("/JobCreate")


# (method, path, refused before although schema-valid, its neighbour inside the bounds)
BOUNDED = [
    ("POST", "/acquisitions", {"exposure_s": 0.001, "channels": [5]}, {"channels": [0, 4]}),
    ("PUT", "/devices/galvo/position", {"x_deg": 0.0, "y_deg": 10.5}, {"y_deg": 10.0}),
    ("POST", "/acquisitions", {"exposure_s": 0.001, "position_deg": [-10.5, 0]}, None),
    ("POST", "/scans", {"nx": 1, "ny": 1, "dwell_time_s": 0.001, "filter": "blue"}, None),
    ("POST", "/scans", {"nx": 2, "ny": 1, "dwell_time_s": 0.001, "x_range_deg": [0, 11]}, None),
]


@pytest.mark.parametrize("method, path, body, fixed", BOUNDED)
def test_the_document_refuses_what_the_daemon_refuses(lab, doc, method, path, body, fixed):
    admin = {"Authorization": f"Bearer {lab.tokens['admin']}"}
    assert not _valid(doc, method, path, body)
    r = lab.http.request(method, lab.url + API + path, json=body, headers=admin, timeout=30)
    assert r.status_code == 422 and r.json()["error"] == "InputError", r.text
    if fixed is None:
        return
    ok = {**body, **fixed}
    assert _valid(doc, method, path, ok)
    r = lab.http.request(method, lab.url + API + path, json=ok, headers=admin, timeout=30)
    assert r.status_code in (200, 201), r.text
    if path == "/acquisitions":  # stopped, and finished before the next case moves the galvo
        url = lab.url + API + f"/acquisitions/{r.json()['id']}"
        stop = lab.http.post(url + "/stop", headers=admin, timeout=30)
        assert stop.status_code in (200, 409)  # 409: already finished

        def ended() -> bool:
            state = lab.http.get(url, headers=admin, timeout=30).json()["state"]
            return state not in ("queued", "running")

        wait_until(ended, 60, "the acquisition to end")


def test_gains_belong_to_the_rgb_render_in_schema_and_daemon(lab, doc, clients):
    one = {"kind": "render", "image_job_id": "job_x", "fps": 10, "gains": "1,1,1"}
    rgb = {"kind": "render", "rgb_image_job_ids": ["job_x"] * 3, "fps": 10, "gains": "1,1,1"}
    both = {**rgb, "image_job_id": "job_x"}
    admin = {"Authorization": f"Bearer {lab.tokens['admin']}"}
    for path in ("/jobs", "/jobs/estimate"):
        assert not _valid(doc, "POST", path, one) and not _valid(doc, "POST", path, both)
        assert _valid(doc, "POST", path, rgb)
        for body, why in ((one, "gains apply to RGB renders"), (both, "drop image_job_id")):
            r = lab.http.post(lab.url + API + path, json=body, headers=admin, timeout=30)
            assert r.status_code == 422 and why in r.json()["detail"], r.text
        r = lab.http.post(lab.url + API + path, json=rgb, headers=admin, timeout=30)
        assert r.status_code == 404, r.text  # valid: the image jobs are looked up
    # the client refuses it before sending, with the daemon's words
    with pytest.raises(InputError, match="gains apply to RGB renders"):
        clients["analyst"].submit_render("job_x", 10, gains="1,1,1")


def test_a_field_of_another_kind_is_named(lab, acq):
    admin = {"Authorization": f"Bearer {lab.tokens['admin']}"}
    for body, why in (
        ({"dataset_id": acq, "bands": ["0:1e3"], "fps": 1}, "fps is not a field of probe jobs"),
        ({"kind": "image", "dataset_id": acq, "pixels": [0]}, "pixels is not a field of image"),
        ({"kind": "ghost", "dataset_id": acq}, "kind must be 'probe' (the default), 'image'"),
    ):
        r = lab.http.post(lab.url + API + "/jobs", json=body, headers=admin, timeout=30)
        assert r.status_code == 422 and why in r.json()["detail"], r.text
        assert "\n" not in r.json()["detail"]


def test_the_typed_client_sends_the_models(clients, acq):
    an = clients["analyst"]
    est = an.estimate(ProbeJob(dataset_id=acq, bands=["1000:1400"]))
    assert isinstance(est, JobEstimate) and est.n_pixels == 1 and est.n_frequencies > 0
    job = an.submit_probe(acq, bands=["1000:1400"], priority=2)
    assert isinstance(job, JobPublic) and job.kind == "probe" and job.priority == 2
    done = an.wait_job(job.id, timeout_s=120)
    assert done.state == "done", done.error
    # it probed every photon of the dataset, in the band it was given, as the DC says
    n = an.dataset(acq).n_records
    assert done.result["n_timestamps"] == n and done.result["exposure"] == pytest.approx(0.005)
    assert done.result["dc"] == pytest.approx(n / 0.005, rel=1e-9)
    assert all(1000 <= c["frequency"] <= 1400 for c in done.result["components"])
    # a body without kind is a probe job (clients written before the kinds were typed)
    r = an._http.post("/jobs/estimate", json={"dataset_id": acq, "bands": ["1000:1400"]})
    assert r.status_code == 200 and r.json() == est.model_dump()
    with pytest.raises(InputError, match="image jobs need a scan") as e:  # the daemon's
        an.submit_image(acq, frequencies_hz=[1234.5])
    assert e.value.status_code == 422


def test_a_photon_file_of_any_name_is_read_by_its_content(lab, clients, tmp_path):
    ticks = tmp_path / "ticks.bin"
    with open(ticks, "wb") as fh:
        np.save(fh, np.arange(0, 10**9, 997, dtype=np.int64))
    ds = clients["analyst"].upload_dataset(ticks, resolution_s="4e-12")
    assert ds.filename == "ticks.bin" and ds.n_records == len(range(0, 10**9, 997))
    png = tmp_path / "file.png"
    png.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(64))
    with pytest.raises(InputError, match="neither a .npy nor a PicoQuant .ptu") as e:
        clients["analyst"].upload_dataset(png)
    assert e.value.status_code == 422 and "\n" not in str(e.value)


def test_each_body_is_its_kinds_model():
    cases = {
        "probe": ({"dataset_id": "d", "fmax_hz": 1e6}, ProbeJob),
        "image": ({"kind": "image", "dataset_id": "d", "frequencies_hz": [1.0]}, ImageJob),
        "render": ({"kind": "render", "image_job_id": "j", "fps": "1e3"}, RenderJob),
        "rgb": (
            {"kind": "render", "rgb_image_job_ids": ["r", "g", "b"], "zoom": "1:10"},
            RgbRenderJob,
        ),
    }
    for name, (body, model) in cases.items():
        job = JobCreate.model_validate(body).job
        assert type(job) is model, name
        # what is stored and sent is the same model again
        again = JobCreate.model_validate(json.loads(job.model_dump_json())).job
        assert again == job, name


def test_rows_stored_before_the_kinds_were_typed_still_run():
    """A queued row of the flat model (every kind's fields, the others unset or at their
    defaults) is read as its kind's model, so a restart runs it."""
    from fluxprobe.server.jobkinds import stored_job

    flat = {
        "kind": "render", "dataset_id": "ds_1", "bands": None, "engine": "auto", "eps": 1e-9,
        "exhaustive": False, "pixels": None, "channel": None, "priority": 1,
        "image_job_id": "job_r", "rgb_image_job_ids": ["job_r", "job_g", "job_b"],
        "gains": "1,0.75,0.4", "fps": "2e3", "n_frames": 2, "cross_orders": 2,
    }  # fmt: skip
    job = stored_job("render", json.dumps(flat))
    assert isinstance(job, RgbRenderJob) and job.gains == "1,0.75,0.4" and job.priority == 1
    mono = {**flat, "rgb_image_job_ids": None, "gains": None}
    job = stored_job("render", json.dumps(mono))
    assert isinstance(job, RenderJob) and job.image_job_id == "job_r" and job.n_frames == 2
    probe = {**flat, "kind": "probe", "bands": ["0:1e3"], "image_job_id": None, "fps": None}
    probe |= {"rgb_image_job_ids": None, "gains": None}
    job = stored_job("probe", json.dumps(probe))
    assert isinstance(job, ProbeJob) and job.bands == ["0:1e3"] and job.dataset_id == "ds_1"
