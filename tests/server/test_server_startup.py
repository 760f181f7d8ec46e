"""What a daemon's helper processes load: the device worker (spawned at every start of the
daemon) and ``fluxprobe token`` import the modules they run, not the web app, FastAPI and
Dask (``fluxprobe.server`` exports its names lazily).  Before, the worker imported the
whole daemon through the package: ~2.5 s of CPU per daemon start on this 2-core VM, ~1.3 s
after; ``fluxprobe token create`` 2.6 s, 0.9 s after."""

from __future__ import annotations

import subprocess
import sys

import pytest
from server_helpers import ROOT

HEAVY = ("fastapi", "starlette", "uvicorn", "distributed", "dask", "fluxprobe.server.app")


def _loaded(code: str, heavy: tuple[str, ...] = HEAVY) -> list[str]:
    """The ``heavy`` modules loaded after ``code`` runs in a fresh interpreter."""
    p = subprocess.run(
        [
            sys.executable,
            "-c",
            f"{code}\nimport sys\nprint([m for m in {heavy!r} if m in sys.modules])",
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert p.returncode == 0, p.stderr
    return eval(p.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize(
    "what, code",
    [
        # what a spawned worker unpickles: its target and the lab config it is given
        (
            "the device worker",
            "import pickle\nfrom fluxprobe.server import device_worker, settings\n"
            "from fluxprobe.lab import config\n"
            "pickle.loads(pickle.dumps(device_worker.main))",
        ),
        (
            "fluxprobe token",
            "from fluxprobe.server.auth import TokenStore\n"
            "from fluxprobe.server.db import Database",
        ),
    ],
)
def test_helper_processes_do_not_import_the_web_app_or_dask(what, code):
    assert _loaded(code) == [], what


def test_the_package_still_exports_the_app_factory_and_serve():
    from fluxprobe import server

    assert set(dir(server)) >= {"build_app", "load_settings", "Settings", "API_PREFIX", "serve"}
    from fluxprobe.server import API_PREFIX, Settings, build_app, load_settings

    assert API_PREFIX == "/api/v1" and callable(build_app) and callable(load_settings)
    assert isinstance(load_settings(data_dir="/tmp/x", devices_enabled=False), Settings)
    with pytest.raises(AttributeError, match="no attribute 'nonsense'"):
        server.nonsense  # noqa: B018


def test_the_app_imports_dask_with_its_first_job_only(tmp_path):
    """The in-process LocalCluster starts with the first job (``JobRunner._connect``): the
    app built, its state started and stopped, has not imported Dask (~1.4 s of CPU of a daemon's
    ~3.7 s start here); every job test runs a job on it."""
    code = (
        "from fluxprobe.server import build_app, load_settings\n"
        "from fluxprobe.server.state import AppState\n"
        f"s = load_settings(data_dir={str(tmp_path)!r}, devices_enabled=False)\n"
        "build_app(s)\n"
        "async def up_and_down():\n"
        "    st = AppState(s)\n"
        "    await st.start()\n"
        "    await st.stop()\n"
        "import asyncio\n"
        "asyncio.run(up_and_down())"
    )
    assert _loaded(code, ("distributed", "dask")) == []


def test_a_cluster_that_does_not_start_fails_the_job_with_the_reason(tmp_path, monkeypatch):
    """The cluster starts with the first job now, so its failure is that job's: ``failed``
    with one line saying why (not a job left ``running``), and the daemon keeps serving."""
    import numpy as np
    from server_helpers import ThreadServer, make_tokens

    from fluxprobe.client.http import Client
    from fluxprobe.server import jobs

    async def no_cluster(settings):
        raise OSError("no room for the scheduler")

    monkeypatch.setattr(jobs, "connect", no_cluster)
    tokens = make_tokens(tmp_path)
    npy = tmp_path / "ticks.npy"
    np.save(npy, np.arange(0, 10**9, 10**5, dtype=np.int64))
    with ThreadServer(tmp_path, devices_enabled=False) as srv:
        with Client(srv.url, tokens["analyst"]) as an:
            ds = an.upload_dataset(npy, resolution_s="1e-9")
            job = an.wait_job(an.submit_job(ds.id, bands=["1:10"]).id, timeout_s=60)
            assert job.state == "failed", job
            assert job.error == (
                "the Dask cluster did not start: OSError: no room for the scheduler"
            ), job.error
            assert an.health().status == "ok"
