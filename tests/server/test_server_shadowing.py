"""A restarted device worker imports our packages, whatever folders lie on its sys.path.

Issue 14, finding 1: Dask puts its worker directory (which holds a ``storage/`` spill
folder) first on ``sys.path``, and device workers spawned later inherit it, so with the old
top-level package names every acquisition after a worker crash failed with
``ImportError: cannot import name 'AcquisitionWriter' from 'storage'``.  With one
``fluxprobe`` namespace no folder called ``storage``, ``server`` or ``probing`` can shadow
us.  This test puts decoy packages of those names first on the daemon's path (as Dask
does), kills the worker, and needs the next acquisition and a scan to succeed.
"""

from __future__ import annotations

import os
import signal

from server_helpers import Daemon, free_port, make_tokens, wait_until

DECOYS = ("storage", "server", "probing", "drivers", "client", "lab")


def test_worker_restarted_after_a_crash_is_not_shadowed(tmp_path):
    from fluxprobe.client.http import Client

    decoy = tmp_path / "decoy"
    for name in DECOYS:
        (decoy / name).mkdir(parents=True)
        (decoy / name / "__init__.py").write_text(
            f"raise ImportError('decoy {name} package was imported')\n"
        )
    data = tmp_path / "data"
    data.mkdir()
    tokens = make_tokens(data)
    d = Daemon(data, free_port(), env={"PYTHONPATH": str(decoy)}).start()
    try:
        with Client(d.url, tokens["operator"]) as op:
            first = op.wait_acquisition(op.acquire(0.05).id, timeout_s=60)
            assert first.state == "complete", first.error
            pid = op.devices().worker.pid
            os.kill(pid, signal.SIGKILL)
            wait_until(
                lambda: (w := op.devices().worker).state == "ready" and w.pid != pid,
                90,
                "the device worker to restart",
            )
            again = op.wait_acquisition(op.acquire(0.05).id, timeout_s=60)
            assert again.state == "complete", again.error
            assert again.n_records > 0
            sc = op.wait_scan(op.scan(2, 2, 0.02, settle_time_s=0.0).id, timeout_s=60)
            assert sc.state == "complete" and sc.pixels_done == 4, sc.error
    finally:
        d.stop()
