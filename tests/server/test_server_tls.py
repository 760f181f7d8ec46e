"""``fluxprobe serve --ssl-certfile/--ssl-keyfile`` (issue 14, finding 8: TLS before the
docs show ``host: 0.0.0.0``): with a self-signed certificate made by the ``openssl`` CLI,
HTTPS and WSS work and plain HTTP gets no answer; a certificate without its key is one
line and a non-zero exit."""

from __future__ import annotations

import json
import shutil
import ssl
import subprocess
import sys

import httpx
import pytest
from server_helpers import ROOT, ThreadServer, make_tokens

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl CLI")


@pytest.fixture(scope="module")
def cert(tmp_path_factory):
    d = tmp_path_factory.mktemp("tls")
    key, crt = d / "key.pem", d / "cert.pem"
    subprocess.run(
        ["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1"]
        + ["-keyout", str(key), "-out", str(crt), "-subj", "/CN=localhost"]
        + ["-addext", "subjectAltName=IP:127.0.0.1,DNS:localhost"],
        check=True,
        capture_output=True,
    )
    return crt, key


def test_https_and_wss_work_and_plain_http_is_refused(tmp_path, cert):
    crt, key = cert
    tokens = make_tokens(tmp_path)
    ctx = ssl.create_default_context(cafile=str(crt))
    with ThreadServer(tmp_path, serve_config=True, ssl_certfile=crt, ssl_keyfile=key) as s:
        url = f"https://127.0.0.1:{s.port}/api/v1"
        h = {"Authorization": f"Bearer {tokens['analyst']}"}
        with httpx.Client(verify=ctx, timeout=10) as c:
            assert c.get(url + "/health").json()["status"] == "ok"
            assert c.get(url + "/whoami", headers=h).json()["name"] == "analyst"
            ticket = c.post(url + "/ws-ticket", headers=h).json()["ticket"]
        from websockets.sync.client import connect

        with connect(f"wss://127.0.0.1:{s.port}/api/v1/ws?ticket={ticket}", ssl=ctx) as ws:
            assert json.loads(ws.recv(timeout=10))["type"] == "hello"
        with pytest.raises(httpx.HTTPError):  # plain HTTP: the TLS handshake fails, no answer
            httpx.get(f"http://127.0.0.1:{s.port}/api/v1/health", timeout=5)
        with pytest.raises(httpx.HTTPError):  # an unknown certificate is refused by default
            httpx.get(url + "/health", timeout=5)


def test_a_certificate_without_its_key_is_one_line(tmp_path, cert):
    cmd = [sys.executable, "-m", "fluxprobe.cli", "serve", "--data-dir", str(tmp_path)]
    r = subprocess.run(
        cmd + ["--ssl-certfile", str(cert[0])], cwd=ROOT, capture_output=True, text=True
    )
    assert r.returncode != 0
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "ssl_keyfile" in r.stderr and "Traceback" not in r.stderr
    r = subprocess.run(
        cmd + ["--ssl-certfile", str(tmp_path / "none.pem"), "--ssl-keyfile", str(cert[1])],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert r.returncode != 0 and "not a readable file" in r.stderr, r.stderr
