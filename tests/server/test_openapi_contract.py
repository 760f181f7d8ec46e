"""The OpenAPI document against what the daemon really sends (issue 14, finding 8).

Regression tests of what contract fuzzing found: undeclared 401/403/404/409/400 answers,
a 422 body shape (FastAPI's ``HTTPValidationError``) the daemon never sends, a 405
``Allow`` naming only one route's methods, lax scalars (``false`` taken as the number 0),
and the WebSocket's acquisition progress typed ``progress`` while documented
``acquisition_progress``.  One real daemon (``conftest.lab``).
"""

from __future__ import annotations

import time

import httpx
import pytest
from pydantic import TypeAdapter

from fluxprobe.contract import ErrorBody
from fluxprobe.contract_ws import WS_MESSAGES, WS_TOPICS, WsMessage

API = "/api/v1"


@pytest.fixture(scope="module")
def doc(lab):
    return lab.http.get(lab.url + "/openapi.json", timeout=30).json()


def _ops(doc):
    for path, ops in doc["paths"].items():
        for method, op in ops.items():
            yield method.upper(), path, op


def test_every_operation_declares_its_error_answers(doc):
    assert "HTTPValidationError" not in doc["components"]["schemas"]
    err = {"$ref": "#/components/schemas/ErrorBody"}
    for method, path, op in _ops(doc):
        codes = op["responses"]
        where = f"{method} {path}"
        for code, resp in codes.items():
            if code.startswith(("4", "5")):
                assert resp["content"]["application/json"]["schema"] == err, where
        assert {"400", "413"} <= set(codes), where
        if path != f"{API}/health":
            assert "401" in codes, where  # every endpoint but health needs a token
        if "{" in path:
            assert "404" in codes, where
        if op.get("parameters") or op.get("requestBody"):
            assert "422" in codes, where
    by_id = {op["operationId"]: set(op["responses"]) for _m, _p, op in _ops(doc)}
    assert {"403", "409"} <= by_id["create_scan"]  # role, hardware lease
    assert {"403", "409"} <= by_id["delete_dataset"]  # owner, in use
    assert "403" in by_id["update_queue"] and "403" not in by_id["list_datasets"]


def test_extra_statuses_name_real_operations(doc):
    from fluxprobe.server.openapi import EXTRA

    ids = {op["operationId"] for _m, _p, op in _ops(doc)}
    assert set(EXTRA) <= ids


def test_declared_answers_are_the_ones_sent(lab, doc):
    """A 401, 403, 404, 409 and 422 from the real daemon, each declared and an ErrorBody."""
    admin = {"Authorization": f"Bearer {lab.tokens['admin']}"}
    an = {"Authorization": f"Bearer {lab.tokens['analyst']}"}
    op2 = {"Authorization": f"Bearer {lab.tokens['operator2']}"}
    with httpx.Client(base_url=lab.url + API, timeout=30) as c:
        assert c.post("/devices/lease", headers=admin).status_code == 200
        sent = [
            ("get_queue", c.get("/queue")),
            ("update_queue", c.patch("/queue", json={"paused": True}, headers=an)),
            ("get_job", c.get("/jobs/job_nope", headers=an)),
            ("take_lease", c.post("/devices/lease", headers=op2)),
            ("get_history", c.get("/history", params={"limit": 2**63}, headers=an)),
        ]
        assert c.delete("/devices/lease", headers=admin).status_code == 204
    codes = [r.status_code for _op, r in sent]
    assert codes == [401, 403, 404, 409, 422]
    by_id = {op["operationId"]: op["responses"] for _m, _p, op in _ops(doc)}
    for op_id, r in sent:
        assert str(r.status_code) in by_id[op_id], op_id
        body = ErrorBody.model_validate(r.json())
        assert body.detail and "\n" not in body.detail and body.error != "ApiError"


def test_405_allow_names_every_documented_method(lab):
    with httpx.Client(base_url=lab.url + API, timeout=30) as c:
        for path, allow in (
            ("/scans", "GET, POST"),
            ("/jobs/estimate", "POST"),  # not /jobs/{job_id}'s GET, DELETE
            ("/devices/lease", "DELETE, POST"),
            ("/queue", "GET, PATCH"),
        ):
            r = c.request("OPTIONS", path)
            assert r.status_code == 405 and r.headers["allow"] == allow, (path, r.headers)


@pytest.mark.parametrize(
    "method, path, body",
    [
        ("PATCH", "/queue", {"paused": 0}),
        ("PUT", "/devices/galvo/position", {"x_deg": 0.0, "y_deg": False}),
        ("POST", "/scans", {"nx": 1, "ny": 1, "dwell_time_s": 0.001, "settle_time_s": False}),
        ("POST", "/acquisitions", {"exposure_s": 0.001, "position_deg": [0, False]}),
        ("PATCH", "/devices/tdc", {"channels_enabled": [False, 0]}),
        ("PATCH", "/devices/tdc", {"sync_divider": True}),
        ("PATCH", "/devices/tdc", {"cfd_zero_cross_mV": [-2281, 0]}),
    ],
)
def test_scalars_of_the_wrong_json_type_are_refused(lab, method, path, body):
    """These were accepted (200/201): ``false`` as 0.0, ``0`` as ``false``; the TDC's
    ranges were checked by the driver only (a schema-valid body got 422)."""
    admin = {"Authorization": f"Bearer {lab.tokens['admin']}"}
    r = lab.http.request(method, lab.url + API + path, json=body, headers=admin, timeout=30)
    assert r.status_code == 422, r.text
    assert r.json()["error"] == "InputError"


def test_galvo_targets_beyond_the_limits_are_refused_when_requested(lab):
    """Fuzzed acquisitions and scans at 1e16 degrees were queued (201) and failed when they
    started; the simulated galvo's limits are +-10 degrees."""
    admin = {"Authorization": f"Bearer {lab.tokens['admin']}"}
    with httpx.Client(base_url=lab.url + API, headers=admin, timeout=30) as c:
        for url, body in (
            ("/acquisitions", {"exposure_s": 0.001, "position_deg": [0.0, 1.2e8]}),
            ("/scans", {"nx": 2, "ny": 2, "dwell_time_s": 0.001, "x_range_deg": [-5, 3.6e16]}),
            ("/scans", {"nx": 2, "ny": 2, "dwell_time_s": 0.001, "y_range_deg": [-10.5, 0]}),
        ):
            r = c.post(url, json=body)
            assert r.status_code == 422 and "beyond the limits" in r.json()["detail"], r.text
        r = c.post(
            "/scans", json={"nx": 2, "ny": 1, "dwell_time_s": 0.001, "x_range_deg": [-10, 10]}
        )
        assert r.status_code == 201, r.text
        assert c.post(f"/scans/{r.json()['id']}/abort").status_code in (200, 409)


def test_integral_numbers_are_integers(lab):
    """JSON Schema's integer includes 3.0 (refused before: a schema-valid body, 422)."""
    admin = {"Authorization": f"Bearer {lab.tokens['admin']}"}
    with httpx.Client(base_url=lab.url + API, headers=admin, timeout=30) as c:
        r = c.post("/scans", json={"nx": 2.0, "ny": 1, "dwell_time_s": 0.002})
        assert r.status_code == 201, r.text
        assert c.post(f"/scans/{r.json()['id']}/abort").status_code in (200, 409)


def test_websocket_messages_are_the_documented_ones(lab, clients, doc):
    """Every message of a feed during an acquisition, a scan and a job validates against
    the contract's WsMessage; acquisition progress is typed ``acquisition_progress`` (it
    went out as ``progress``, the device worker's event name)."""
    for name, (model, _topic) in WS_MESSAGES.items():
        assert f"`{name}`" in doc["info"]["description"]
        assert model.__name__ in doc["components"]["schemas"]
    op = clients["admin"]  # the earlier tests' hardware lease is the admin's
    adapter = TypeAdapter(WsMessage)
    seen: list[dict] = []
    with clients["analyst"].watch(list(WS_TOPICS)) as feed:
        seen.append(feed.hello)
        acq = op.acquire(exposure_s=0.3)
        scan = op.scan(2, 2, 0.02)
        deadline = time.monotonic() + 90
        done: set[str] = set()
        while time.monotonic() < deadline and done != {acq.id, scan.id}:
            try:
                m = feed.recv(2)
            except TimeoutError:
                continue
            seen.append(m)
            if m["type"] == "run" and m["state"] in ("complete", "failed", "aborted"):
                done.add(m["id"])
            done &= {acq.id, scan.id}  # an earlier test's aborted scan may report too
        assert done == {acq.id, scan.id}
    types = {m["type"] for m in seen}
    assert {"hello", "subscribed", "acquisition_progress", "scan_progress", "run"} <= types
    assert types <= set(WS_MESSAGES), types - set(WS_MESSAGES)
    for m in seen:
        adapter.validate_python(m)  # every field as documented
