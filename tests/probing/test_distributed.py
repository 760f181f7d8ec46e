"""Band chunks on a real Dask cluster: a `dask scheduler` and a `dask worker` started as
separate processes on loopback give the same result as in-process threads."""

import shutil
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from fluxprobe.probing.nufft import NufftSettings, scan_band
from fluxprobe.probing.parallel import DaskExecutor, make_executor
from fluxprobe.probing.plan import parse_band, resolve_bands
from fluxprobe.probing.scan import fluxrec
from fluxprobe.probing.simulate import load_scene, simulate


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def cluster():
    if shutil.which("dask") is None and not _has_module("distributed"):
        pytest.skip("dask distributed not installed")
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    sched = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "distributed.cli.dask_scheduler",
            "--host",
            "127.0.0.1",
            "--port",
            str(port),
            "--dashboard-address",
            ":0",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    worker = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "distributed.cli.dask_worker",
            addr,
            "--nthreads",
            "2",
            "--no-nanny",
            "--dashboard-address",
            ":0",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.time() + 60
        ex = None
        while time.time() < deadline:
            try:
                ex = DaskExecutor(addr, timeout_s=5)
                if ex.describe()["workers"] >= 1:
                    break
                ex.close()
                ex = None
            except Exception:
                ex = None
            time.sleep(0.5)
        if ex is None:
            pytest.fail("dask scheduler/worker did not come up")
        yield ex
        ex.close()
    finally:
        for p in (worker, sched):
            p.terminate()
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()


def _has_module(name):
    import importlib.util

    return importlib.util.find_spec(name) is not None


def test_external_scheduler_and_worker_give_identical_results(cluster):
    s = simulate(load_scene("probing/scenes/tones.json"))
    band = resolve_bands(s, [parse_band("1e3:3e6")])[0]
    st = NufftSettings(sub_band=1 << 14, anchor=8)
    ref = scan_band(band, st)
    got = scan_band(band, st, executor=cluster)
    assert np.array_equal(ref.index, got.index)
    assert np.array_equal(ref.coeff, got.coeff)
    # and the whole FLUXREC on the cluster finds the same components
    a = fluxrec(s, [parse_band("0:1e5")])
    b = fluxrec(s, [parse_band("0:1e5")], executor=cluster)
    assert [c.frequency for _, c in a.components] == [c.frequency for _, c in b.components]
    assert b.engine["executor"] == "dask" and b.engine["workers"] >= 1


def test_bad_scheduler_address_is_one_line():
    from fluxprobe.errors import InputError

    with pytest.raises(InputError, match="--scheduler"):
        make_executor("nonsense")
