"""``/health`` says what stops the daemon (issue 14, finding 3 and item 8: it said "ok"
with the disk full or the worker broken), and a full database is a DiskFull, not a 500."""

from __future__ import annotations

import os

import httpx
import pytest
from server_helpers import ThreadServer, wait_until

from fluxprobe.errors import DiskFull, is_disk_full


def test_health_is_degraded_with_the_reasons_and_documented(tmp_path):
    # a disk "full" by its threshold (above any real free space) and a worker that cannot
    # start in time: both named, the status is not "ok"
    with ThreadServer(tmp_path, disk_full_bytes=2**62, device_start_timeout_s=0.01) as srv:
        h = wait_until(
            lambda: (
                (h := httpx.get(srv.url + "/api/v1/health").json())["devices"]["worker"]
                != "starting"
                and h
            ),
            30,
            "the worker start to give up",
        )
        st = os.statvfs(tmp_path)
        assert h["status"] == "degraded", h
        assert h["disk"]["state"] == "full" and h["disk"]["full_bytes"] == 2**62
        assert abs(h["disk"]["free_bytes"] - st.f_bavail * st.f_frsize) < 256 * 1024**2
        assert [p.split(":")[0] for p in h["problems"]] == [
            "disk full",
            f"device worker {h['devices']['worker']}",
        ], h
        assert "did not start in 0.01 s" in h["problems"][1]
        schema = httpx.get(srv.url + "/openapi.json").json()["components"]["schemas"]
        assert schema["Health"]["properties"]["status"]["enum"] == ["ok", "degraded"]
        assert schema["DiskPublic"]["properties"]["state"]["enum"] == ["ok", "low", "full"]


def test_disk_states_follow_the_thresholds(tmp_path):
    from fluxprobe.server.disk import disk_public

    free = disk_public(tmp_path, 0, 0)["free_bytes"]
    assert free > 0
    assert disk_public(tmp_path, 0, 0)["state"] == "ok"
    assert disk_public(tmp_path, 2 * free + 2**30, 0)["state"] == "low"
    assert disk_public(tmp_path, 2 * free + 2**30, 2 * free + 2**30)["state"] == "full"
    assert disk_public(tmp_path / "missing", 0, 0) == {
        "state": "full",
        "free_bytes": 0,
        "reserve_bytes": 0,
        "full_bytes": 0,
    }


def test_a_full_database_raises_disk_full(tmp_path):
    """SQLite's own SQLITE_FULL (its page limit reached), translated by the database."""
    from fluxprobe.server.db import Database

    db = Database(tmp_path / "x.db")
    n = db.one("PRAGMA page_count")["page_count"]
    db.execute(f"PRAGMA max_page_count = {n + 2}")
    with pytest.raises(DiskFull, match="disk is full") as ei:
        for i in range(1000):
            db.execute("INSERT INTO meta(key, value) VALUES (?, ?)", (f"k{i}", "x" * 4000))
    assert is_disk_full(ei.value) and is_disk_full(ei.value.__cause__)
    assert db.one("SELECT COUNT(*) AS n FROM meta")["n"] >= 1  # what was written stays
    db.close()
    assert is_disk_full(OSError(28, "No space left on device"))
    assert not is_disk_full(OSError(13, "Permission denied"))
