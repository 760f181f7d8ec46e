"""Dask's HTTP status pages stay on loopback (issue 14, finding 8).

``dashboard_address=None`` does not turn them off: the scheduler still listens on
0.0.0.0:8787 and each worker on 0.0.0.0. The test lists the listening TCP sockets this
process owns (``/proc/self/fd`` inodes against ``/proc/net/tcp{,6}``) while a cluster made
with :func:`loopback_cluster_kwargs` runs; every one must be 127.0.0.1 or ::1.
"""

import os
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not Path("/proc/net/tcp").exists(), reason="needs /proc")

LOOPBACK = {"0100007F", "00000000000000000000000001000000"}  # 127.0.0.1, ::1 (as /proc shows)


def _listening_addresses() -> set[str]:
    mine = set()
    for fd in os.listdir("/proc/self/fd"):
        try:
            link = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            continue
        if link.startswith("socket:["):
            mine.add(link[8:-1])
    out = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            f = line.split()
            if f[3] == "0A" and f[9] in mine:  # LISTEN, ours
                out.add(f[1].rsplit(":", 1)[0])
    return out


def test_in_process_cluster_listens_on_loopback_only():
    from distributed import LocalCluster

    from fluxprobe.probing.parallel import loopback_cluster_kwargs

    before = _listening_addresses()
    with LocalCluster(
        n_workers=1, threads_per_worker=1, **loopback_cluster_kwargs(processes=False)
    ):
        new = _listening_addresses() - before
        assert new, "the cluster should listen somewhere (its HTTP servers)"
        assert new <= LOOPBACK, new


def test_the_executor_used_by_the_cli_listens_on_loopback_only():
    from fluxprobe.probing.parallel import make_executor

    before = _listening_addresses()
    ex = make_executor("local", workers=1)
    try:
        new = _listening_addresses() - before
        assert new and new <= LOOPBACK, new
    finally:
        ex.close()
