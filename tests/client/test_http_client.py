"""client.http and the remote CLI against a real daemon (uvicorn thread, Dask, worker)."""

from __future__ import annotations

import asyncio
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.server.server_helpers import ThreadServer, make_tokens

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def daemon(tmp_path_factory):
    data = tmp_path_factory.mktemp("http")
    tokens = make_tokens(data)
    with ThreadServer(data) as srv:
        srv.tokens = tokens
        yield srv


def _cli(daemon, token: str, *args: str) -> subprocess.CompletedProcess:
    env = {
        **os.environ,
        "PYTHONPATH": str(ROOT),
        "FLUXPROBE_SERVER": daemon.url,
        "FLUXPROBE_TOKEN": token,
    }
    env.pop("FLUXPROBE_DEBUG", None)
    return subprocess.run(
        [sys.executable, "-m", "fluxprobe.cli", *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=120,
    )


def _main(daemon, token: str, capsys, monkeypatch, *args: str) -> subprocess.CompletedProcess:
    """:func:`_cli` in this process (the CLI's ``main``, its exit code and output): a
    process per command cost ~0.8 s of CPU, the interpreter and its imports."""
    from fluxprobe.cli.main import main

    monkeypatch.setenv("FLUXPROBE_SERVER", daemon.url)
    monkeypatch.setenv("FLUXPROBE_TOKEN", token)
    monkeypatch.delenv("FLUXPROBE_DEBUG", raising=False)
    capsys.readouterr()
    try:
        code = main(list(args))
    except SystemExit as exc:  # argparse's refusals
        code = exc.code
    out = capsys.readouterr()
    return subprocess.CompletedProcess(args, code, out.out, out.err)


def test_importing_the_client_stays_light():
    code = (
        "import sys, fluxprobe.client.http, fluxprobe.contract; "
        "bad = [m for m in ('fluxprobe.server', 'zarr', 'pyopencl', 'fastapi', 'distributed', "
        "'numpy') if m in sys.modules]; print(bad)"
    )
    res = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        timeout=60,
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "[]"


def test_async_client_acquires_probes_and_watches(daemon):
    from fluxprobe.client.http import AsyncClient
    from fluxprobe.errors import LimitExceeded, PermissionDenied

    async def go():
        async with (
            AsyncClient(daemon.url, daemon.tokens["operator"]) as op,
            AsyncClient(daemon.url, daemon.tokens["analyst"]) as an,
        ):
            conn, hello = await an.watch(["job"])
            assert hello["type"] == "hello" and hello["user"] == "analyst"
            acq = await op.acquire(exposure_s=0.05, position_deg=(1.0, 2.0))
            for _ in range(600):
                acq = await op.acquisition(acq.id)
                if acq.state not in ("queued", "running"):
                    break
                await asyncio.sleep(0.05)
            assert acq.state == "complete" and acq.n_records > 10000
            ticks = await an.ticks(acq.dataset_id)
            assert ticks.dtype == np.int64 and ticks.size == acq.n_records
            with pytest.raises(PermissionDenied):
                await an.acquire(exposure_s=0.01)
            with pytest.raises(LimitExceeded) as e:
                await an.submit_job(acq.dataset_id, bands=["1:1e11:1"])
            assert e.value.estimate["n_frequencies"] > 1e10
            job = await an.submit_job(acq.dataset_id, bands=["1000:1400"])
            job = await an.wait_job(job.id, timeout_s=60)
            assert job.state == "done"
            assert any(abs(c["frequency"] - 1234.5) < 3 for c in job.result["components"])
            seen = []
            while not any(m.get("id") == job.id and m["state"] == "done" for m in seen):
                seen.append(json.loads(await asyncio.wait_for(conn.recv(), 10)))
            assert {m["type"] for m in seen} <= {"job", "subscribed"}
            await conn.close()

    asyncio.run(go())


def test_websocket_refuses_a_bad_ticket(daemon):
    from websockets.sync.client import connect

    url = daemon.url.replace("http", "ws") + "/api/v1/ws?ticket=nope"
    with connect(url) as ws:
        with pytest.raises(Exception) as e:
            ws.recv(timeout=5)
    assert "4401" in str(e.value) or getattr(e.value, "rcvd", None).code == 4401


def test_remote_cli_end_to_end(daemon, tmp_path, capsys, monkeypatch):
    """The first command in a process of its own (``python -m fluxprobe.cli``, its
    environment), the others in-process (:func:`_main`)."""
    op, an = daemon.tokens["operator"], daemon.tokens["analyst"]
    res = _cli(daemon, op, "remote", "acquire", "--exposure", "0.05")
    assert res.returncode == 0, res.stderr
    ds = res.stdout.split("dataset ")[1].split()[0]
    assert res.stdout.startswith("acq_") and "complete" in res.stdout
    res = _main(
        daemon,
        op,
        capsys,
        monkeypatch,
        "remote",
        "scan",
        "--nx",
        "4",
        "--ny",
        "4",
        "--dwell",
        "0.01",
    )
    assert res.returncode == 0, res.stderr
    assert "16/16 pixels" in res.stdout
    res = _main(daemon, an, capsys, monkeypatch, "datasets")
    assert res.returncode == 0 and ds in res.stdout and "scan" in res.stdout
    out = tmp_path / "ticks.npy"
    res = _main(daemon, an, capsys, monkeypatch, "datasets", "fetch", ds, "-o", str(out))
    assert res.returncode == 0, res.stderr
    assert np.load(out).dtype == np.int64
    result = tmp_path / "RESULT.json"
    res = _main(
        daemon,
        an,
        capsys,
        monkeypatch,
        "jobs",
        "submit",
        ds,
        "--band",
        "1000:1400",
        "--wait",
        "-q",
        "-o",
        str(result),
    )
    assert res.returncode == 0, res.stderr
    comps = json.loads(result.read_text())["components"]
    assert any(abs(c["frequency"] - 1234.5) < 3 for c in comps)
    res = _main(daemon, an, capsys, monkeypatch, "queue")
    assert res.returncode == 0 and res.stdout.startswith("queue running")
    res = _main(daemon, an, capsys, monkeypatch, "jobs", "history")
    assert res.returncode == 0 and "done" in res.stdout
    # errors: one line, non-zero, no traceback
    for token, args, needle in (
        (an, ("remote", "acquire", "--exposure", "0.01"), "operator"),
        ("fp_bad", ("datasets",), "token"),
        (an, ("jobs", "submit", ds, "--band", "1:1e11:1"), "limit"),
    ):
        res = _main(daemon, token, capsys, monkeypatch, *args)
        err = res.stderr.strip()
        assert res.returncode == 2 and "Traceback" not in err and len(err.splitlines()) == 1
        assert needle in err, err
