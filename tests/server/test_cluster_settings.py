"""Cluster settings (issue 22): what the daemon refuses at start-up, the SLURM cluster its
settings build, the version check's comparison, and store copies over ``file://``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fluxprobe.errors import InputError
from fluxprobe.server.settings import load_settings

STORE = "s3://lab-bucket/fluxprobe"


def _load(tmp_path, **kw):
    return load_settings(data_dir=str(tmp_path), devices_enabled=False, **kw)


def test_the_embedded_default_is_unchanged(tmp_path):
    s = _load(tmp_path)
    assert s.dask_scheduler_address is None and s.dask_jobqueue is None
    assert s.job_store_url is None and not s.external_cluster


@pytest.mark.parametrize(
    "kw, words",
    [
        ({"dask_scheduler_address": "tcp://127.0.0.1:8786"}, "needs job_store_url"),
        (
            {"dask_scheduler_address": "tcp://10.0.0.5:8786", "job_store_url": STORE},
            "leaves this host in clear text: use tls://",
        ),
        ({"dask_scheduler_address": "tls://10.0.0.5:8786", "job_store_url": STORE}, "dask_tls_"),
        ({"dask_scheduler_address": "ws://h:1", "job_store_url": STORE}, "tcp:// or tls://"),
        ({"dask_jobqueue": {"kind": "condor"}, "job_store_url": STORE}, "one of lsf, pbs"),
        ({"job_store_url": "s3://AKIA123:hunter2@bucket/x"}, "without credentials"),
        ({"job_store_options": {"secret": "x"}}, "job_store_options secret"),
        (
            {"job_store_options": {"client_kwargs": {"aws_secret_access_key": "x"}}},
            "client_kwargs.aws_secret_access_key: credentials come from the environment",
        ),
    ],
)
def test_unsafe_or_unworkable_cluster_settings_are_refused_in_one_line(tmp_path, kw, words):
    with pytest.raises(InputError) as e:
        _load(tmp_path, **kw)
    msg = str(e.value)
    assert words in msg and "\n" not in msg
    assert "hunter2" not in msg


def test_plaintext_on_a_private_network_needs_saying_so(tmp_path):
    s = _load(
        tmp_path,
        dask_scheduler_address="tcp://scheduler:8786",
        job_store_url=STORE,
        job_store_options={"endpoint_url": "http://minio:9000"},
        dask_allow_plaintext=True,
    )
    assert s.external_cluster and s.job_store_options == {"endpoint_url": "http://minio:9000"}


def test_tls_files_build_a_security_object_that_requires_encryption(tmp_path):
    from fluxprobe.server.cluster import security

    files = {}
    for name in ("ca", "cert", "key"):
        files[name] = tmp_path / f"{name}.pem"
        files[name].write_text("-----BEGIN-----\n")
    s = _load(
        tmp_path,
        dask_scheduler_address="tls://10.0.0.5:8786",
        job_store_url=STORE,
        dask_tls_ca_file=str(files["ca"]),
        dask_tls_cert_file=str(files["cert"]),
        dask_tls_key_file=str(files["key"]),
    )
    sec = security(s)
    assert sec.require_encryption and sec.tls_ca_file == str(files["ca"])
    assert sec.tls_client_cert == str(files["cert"]) and sec.tls_client_key == str(files["key"])


def test_the_slurm_settings_build_a_slurm_cluster_job_script(tmp_path):
    pytest.importorskip("dask_jobqueue")
    from fluxprobe.server.cluster import jobqueue_cluster

    s = _load(
        tmp_path,
        job_store_url=STORE,
        dask_jobqueue={
            "kind": "slurm",
            "jobs": 4,
            "queue": "gpu",
            "account": "imaging",
            "cores": 8,
            "processes": 1,
            "memory": "32GiB",
            "walltime": "02:00:00",
            "job_extra_directives": ["--gres=gpu:1"],
            "job_script_prologue": ["source /opt/fluxprobe/venv/bin/activate"],
            "worker_extra_args": ["--preload", "fluxprobe.server.tasks"],
            "scheduler_options": {"host": "127.0.0.1"},
        },
    )
    cluster = jobqueue_cluster(s)
    try:
        script = cluster.job_script()
    finally:
        cluster.close()
    lines = script.splitlines()
    for want in (
        "#SBATCH -p gpu",
        "#SBATCH -A imaging",
        "#SBATCH -t 02:00:00",
        "#SBATCH --gres=gpu:1",
        "source /opt/fluxprobe/venv/bin/activate",
    ):
        assert want in lines, (want, script)
    cmd = lines[-1]
    assert "distributed.cli.dask_worker tcp://127.0.0.1:" in cmd
    assert "--nthreads 8" in cmd and "--memory-limit 32.00GiB" in cmd
    assert "--preload fluxprobe.server.tasks" in cmd


def test_version_problems_name_each_difference():
    from fluxprobe.server.cluster import version_problems

    mine = {"python": "3.11.7.final.0", "fluxprobe": "0.2.0", "numpy": "2.1.0", "zarr": "3.1"}
    same = {**mine, "python": "3.11.9.final.0"}  # a patch release of Python: the same
    assert version_problems(mine, same) == []
    other = {**mine, "fluxprobe": "0.1.9", "zarr": None}
    assert version_problems(mine, other) == [
        "fluxprobe 0.1.9 there, 0.2.0 here",
        "zarr missing there, 3.1 here",
    ]


def test_a_store_copies_to_file_urls_and_back_exactly(tmp_path):
    """A scan store through ``file://`` (the shared-filesystem case): every object back,
    byte for byte, and readable as the same scan."""
    from fluxprobe.storage import remote
    from fluxprobe.storage.scan import ScanReader, ScanWriter

    rng = np.random.default_rng(3)
    pixels = [np.sort(rng.integers(0, 10**9, 5000)) for _ in range(2)]
    src = tmp_path / "scan.zarr"
    with ScanWriter(src, 2, 1, 4e-12, 4e-3) as w:
        for i, ticks in enumerate(pixels):
            w.write_pixel(i, ticks)
    url = f"file://{tmp_path}/store/inputs/scan.zarr"
    n = remote.put_tree(src, url)
    back = tmp_path / "back" / "scan.zarr"
    assert remote.get_tree(url, back) == n
    files = sorted(p.relative_to(src) for p in src.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(back) for p in back.rglob("*") if p.is_file())
    for f in files:
        assert (src / f).read_bytes() == (back / f).read_bytes()
    a, b = ScanReader(src), ScanReader(back)
    assert a.pixels_done == b.pixels_done == 2
    assert np.array_equal(b.pixel_ticks(1), pixels[1])
    remote.put_marker(f"file://{tmp_path}/store/inputs/STAGED", json.dumps({"bytes": n}))
    assert remote.has_marker(f"file://{tmp_path}/store/inputs/STAGED")
    remote.remove(f"file://{tmp_path}/store")
    assert not (tmp_path / "store").exists()
