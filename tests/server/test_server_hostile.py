"""Hostile requests (issue 14, findings 4 and 8): big bodies, unbounded lists, slow
headers, absurd numbers, and refused requests that used to keep the hardware lease.

The daemon here runs with the uvicorn configuration of ``fluxprobe serve`` and small
limits: ``max_request_bytes`` 64 KiB, ``header_timeout_s`` 1 s.
"""

from __future__ import annotations

import socket
import time

import httpx
import numpy as np
import pytest
from server_helpers import ThreadServer, make_tokens

LIMIT = 64 * 1024


@pytest.fixture(scope="module")
def srv(tmp_path_factory):
    data = tmp_path_factory.mktemp("hostile")
    tokens = make_tokens(data)
    with ThreadServer(
        data, serve_config=True, max_request_bytes=LIMIT, header_timeout_s=1.0, log_level="warning"
    ) as s:
        s.tokens = tokens
        s.api = s.url + "/api/v1"
        yield s


def _h(srv, who: str) -> dict:
    return {"Authorization": f"Bearer {srv.tokens[who]}"}


def _raw(srv, head: bytes, timeout_s: float = 5.0) -> tuple[bytes, float]:
    """Send ``head`` (request line and headers, no body) and read until the server closes."""
    t0 = time.monotonic()
    with socket.create_connection(("127.0.0.1", srv.port), timeout=timeout_s) as s:
        s.sendall(head)
        out = b""
        while True:
            try:
                chunk = s.recv(65536)
            except TimeoutError:
                break
            if not chunk:
                break
            out += chunk
    return out, time.monotonic() - t0


def test_a_declared_big_body_is_refused_before_it_is_read(srv):
    # unauthenticated, 100 MB declared, not one body byte sent: 413 at once
    head = (
        b"POST /api/v1/jobs HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
        b"Content-Length: 100000000\r\n\r\n"
    )
    out, took = _raw(srv, head)
    assert out.startswith(b"HTTP/1.1 413"), out[:200]
    assert b"PayloadTooLarge" in out and b"max_request_bytes" in out
    assert took < 3.0
    r = httpx.post(srv.api + "/tokens", content=b"x" * (LIMIT + 1), headers=_h(srv, "admin"))
    assert r.status_code == 413 and r.json()["error"] == "PayloadTooLarge"


def test_a_streamed_big_body_is_refused_when_it_passes_the_limit(srv):
    sent = 0

    def body():
        nonlocal sent
        for _ in range(200):  # up to 12.8 MB, chunked (no Content-Length)
            sent += 65536
            yield b" " * 65536

    try:
        r = httpx.post(srv.api + "/jobs", content=body(), headers=_h(srv, "analyst"), timeout=10)
        assert r.status_code == 413 and r.json()["error"] == "PayloadTooLarge"
    except httpx.WriteError:
        pass  # the server answered and closed while the client was still sending
    assert sent < 200 * 65536


def test_uploads_keep_their_own_larger_limit(srv, tmp_path):
    ticks = np.cumsum(np.full(40_000, 1000, dtype=np.int64))  # 320 kB > max_request_bytes
    f = tmp_path / "t.npy"
    np.save(f, ticks)
    with open(f, "rb") as fh:
        r = httpx.post(
            srv.api + "/datasets",
            files={"file": ("t.npy", fh)},
            data={"resolution_s": "1e-12"},
            headers=_h(srv, "analyst"),
            timeout=30,
        )
    assert r.status_code == 201, r.text
    srv.dataset_id = r.json()["id"]


def test_request_lists_are_bounded(srv):
    an, op = _h(srv, "analyst"), _h(srv, "operator")
    ds = getattr(srv, "dataset_id", "ds_none")
    r = httpx.post(
        srv.api + "/jobs", json={"dataset_id": ds, "frequencies_hz": [1.0] * 10_001}, headers=an
    )
    assert r.status_code == 422 and "frequencies_hz" in r.json()["detail"]
    r = httpx.post(srv.api + "/jobs", json={"dataset_id": ds, "bands": ["1:2"] * 1001}, headers=an)
    assert r.status_code == 422 and "bands" in r.json()["detail"]
    r = httpx.post(
        srv.api + "/acquisitions", json={"exposure_s": 0.01, "channels": [1] * 65}, headers=op
    )
    assert r.status_code == 422 and "channels" in r.json()["detail"]


def test_absurd_numbers_are_422_with_a_reason(srv):
    an = _h(srv, "analyst")
    r = httpx.get(srv.api + "/history", params={"limit": 2**63}, headers=an)
    assert r.status_code == 422 and "limit" in r.json()["detail"]
    r = httpx.get(srv.api + "/history", params={"limit": 5}, headers=an)
    assert r.status_code == 200
    r = httpx.post(
        srv.api + "/jobs", json={"dataset_id": srv.dataset_id, "bands": ["1:2:5e-324"]}, headers=an
    )
    assert r.status_code == 422, r.text
    assert "STEP" in r.json()["detail"] and "too small" in r.json()["detail"]


def test_a_refused_hardware_request_does_not_take_the_lease(srv):
    op, op2 = _h(srv, "operator"), _h(srv, "operator2")

    def holder():
        lease = httpx.get(srv.api + "/devices", headers=op).json()["lease"]
        return lease and lease["holder"]

    assert holder() is None
    for body in ({"exposure_s": -1}, {"exposure_s": 0.0005}, {"nope": 1}):  # schema, run check
        r = httpx.post(srv.api + "/acquisitions", json=body, headers=op)
        assert r.status_code == 422, r.text
        assert holder() is None, body
    r = httpx.post(srv.api + "/scans", json={"nx": 0, "ny": 2, "dwell_time_s": 0.01}, headers=op)
    assert r.status_code == 422 and holder() is None
    # a valid request takes it; the other operator is refused, and his refusal changes nothing
    r = httpx.post(srv.api + "/acquisitions", json={"exposure_s": 0.01}, headers=op)
    assert r.status_code == 201 and holder() == "operator"
    r = httpx.post(srv.api + "/acquisitions", json={"exposure_s": 0.01}, headers=op2)
    assert r.status_code == 409 and holder() == "operator"
    assert httpx.delete(srv.api + "/devices/lease", headers=op).status_code == 204


def test_slow_headers_are_cut_and_websockets_are_not(srv):
    # headers that never finish: closed after header_timeout_s (1 s), not held
    out, took = _raw(srv, b"GET /api/v1/health HTTP/1.1\r\nHost: x\r\n", timeout_s=10)
    assert out == b"" and 0.8 < took < 4.0, (out, took)
    out, took = _raw(srv, b"", timeout_s=10)  # a connection that sends nothing at all
    assert out == b"" and took < 4.0
    # a normal keep-alive client is unaffected, and a WebSocket outlives the deadline
    from fluxprobe.client.http import Client

    with Client(srv.url, srv.tokens["analyst"]) as an:
        assert an.health().status == "ok"
        with an.watch(["run"]) as feed:
            assert feed.recv(5)["type"] == "subscribed"
            time.sleep(1.8)  # past the header deadline
            assert an.health().status == "ok"
            feed.ws.send('{"subscribe": ["run", "job"]}')
            assert feed.recv(5) == {"type": "subscribed", "topics": ["job", "run"]}


def test_token_create_output_file_is_0600_whatever_the_umask(tmp_path):
    import os
    import stat
    import subprocess
    import sys

    from server_helpers import ROOT

    out = tmp_path / "op.tok"
    cmd = [sys.executable, "-m", "fluxprobe.cli", "token", "create", "--role", "operator"]
    cmd += ["--name", "olga", "--data-dir", str(tmp_path / "d"), "--output", str(out)]
    r = subprocess.run(
        cmd, cwd=ROOT, capture_output=True, text=True, preexec_fn=lambda: os.umask(0o002)
    )
    assert r.returncode == 0, r.stderr
    assert stat.S_IMODE(out.stat().st_mode) == 0o600
    secret = out.read_text().strip()
    assert secret.startswith("fp_") and secret not in r.stdout
    again = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)  # never overwritten
    assert again.returncode != 0 and "exists" in again.stderr
    assert len(again.stderr.strip().splitlines()) == 1 and out.read_text().strip() == secret
