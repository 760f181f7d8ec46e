"""Contract fuzzing of the OpenAPI document against a real daemon (issue 14).

Schemathesis (its CLI, as CI would run it) reads ``/openapi.json`` from a daemon served
with ``fluxprobe serve``'s uvicorn configuration on loopback (simulated lab, unpaced), and
sends generated requests — schema-valid and schema-violating — as an admin and as an
analyst, with every check (server errors, status codes, content types, headers, response
schemas, positive and negative data, unsupported methods, auth, stateful links).  The
document must declare every answer the daemon sends, and no request may give a 5xx.

Bounded for CI: fixed seed, no example database, phases ``fuzzing`` and ``stateful``,
``MAX_EXAMPLES`` = 3 cases per operation and per mode: 150–152 cases as admin and 131 as
analyst (37 operations; at least 100 are asserted; the stateful phase follows the
daemon's answers, so the count can move by a few).  The module, daemon start included,
takes 19 s on an idle 2-core VM and 104 s at load average ~8.  The
hooks in ``contract_hooks.py`` cap fuzzed acquisition/scan durations (≤ 5 ms exposure or
dwell, ≤ 3 x 3 pixels); the schema maxima themselves are tried below, created and then
stopped at once.  The full coverage phase (~1,900 cases per role, ~2 min each) passes too
but is left to manual runs (docs/reliability.md).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import httpx
import pytest
from server_helpers import ROOT, ThreadServer, make_tokens, wait_until

pytest.importorskip("schemathesis")

HERE = Path(__file__).resolve().parent
SEED = 14
MAX_EXAMPLES = 3
API = "/api/v1"


@pytest.fixture(scope="module")
def daemon(tmp_path_factory):
    data = tmp_path_factory.mktemp("contract")
    tokens = make_tokens(data)
    with ThreadServer(data, serve_config=True) as srv:
        srv.tokens = tokens
        yield srv


def _h(srv, who: str) -> dict:
    return {"Authorization": f"Bearer {srv.tokens[who]}"}


@pytest.mark.parametrize("role", ["admin", "analyst"])
def test_schemathesis_finds_no_failure(daemon, role, tmp_path):
    """0 server errors and 0 contract failures, all checks, as ``role``."""
    cmd = [
        sys.executable,
        "-m",
        "schemathesis.cli",
        "--config-file",
        str(HERE / "schemathesis.toml"),
        "run",
        f"{daemon.url}/openapi.json",
        "-H",
        f"Authorization: Bearer {daemon.tokens[role]}",
        "--checks",
        "all",
        "--phases",
        "fuzzing,stateful",
        "--max-examples",
        str(MAX_EXAMPLES),
        "--seed",
        str(SEED),
        "--generation-database",
        "none",
        "--workers",
        "1",
        "--request-timeout",
        "30",
        "--no-color",
    ]
    env = {
        **os.environ,
        "SCHEMATHESIS_HOOKS": "contract_hooks",
        "PYTHONPATH": os.pathsep.join([str(HERE), str(ROOT)]),
    }
    r = subprocess.run(
        cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=400, check=False
    )
    out = r.stdout + r.stderr
    assert r.returncode == 0, out[-6000:]
    m = re.search(r"(\d+) generated", out)
    assert m and int(m.group(1)) >= 100, out[-3000:]  # it really sent requests
    print(f"{role}: {m.group(1)} cases, exit 0")


def test_schema_maxima_are_accepted_and_stopped(daemon):
    """The device-queue bodies at the schema's bounds: the maxima are queued (201) and
    stopped at once; one step beyond is a 422 naming the field — the bounded cases the
    fuzz's duration caps leave out."""
    h = _h(daemon, "admin")
    with httpx.Client(base_url=daemon.url + API, headers=h, timeout=30) as c:
        acq = c.post("/acquisitions", json={"exposure_s": 360000.0})
        assert acq.status_code == 201, acq.text
        scan = c.post("/scans", json={"nx": 1000, "ny": 1000, "dwell_time_s": 360000.0})
        assert scan.status_code == 201, scan.text
        for path in (f"/scans/{scan.json()['id']}/abort", f"/acquisitions/{acq.json()['id']}/stop"):
            r = c.post(path)
            assert r.status_code in (200, 409), r.text  # 409: already finished
        for url, body, field in (
            ("/acquisitions", {"exposure_s": 360000.001}, "exposure_s"),
            ("/acquisitions", {"exposure_s": 0.0015}, "exposure_s"),
            ("/scans", {"nx": 1001, "ny": 1, "dwell_time_s": 0.001}, "nx"),
            ("/scans", {"nx": 2, "ny": 2, "dwell_time_s": 0.001, "settle_time_s": False}, "settle"),
        ):
            r = c.post(url, json=body)
            assert r.status_code == 422, (body, r.text)
            assert r.json()["error"] == "InputError" and field in r.json()["detail"]

        def idle():
            runs = c.get("/acquisitions").json() + c.get("/scans").json()
            return all(x["state"] not in ("queued", "running", "paused") for x in runs)

        wait_until(idle, 60, "the stopped runs to finish")
