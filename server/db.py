"""The daemon's SQLite database (``<data_dir>/fluxprobe.db``): tokens, datasets, runs, jobs.

One connection shared by the event loop and worker threads behind a lock (SQLite in WAL
mode, so ``fluxprobe token create`` can write while the daemon runs).  Rows come back as
dicts; JSON columns are named ``*_json`` and decoded by :func:`loads`.  A write that finds
the disk full raises :class:`fluxprobe.errors.DiskFull` (the API's 507), never a bare
``sqlite3.OperationalError``.
"""

from __future__ import annotations

import json
import sqlite3
import threading
import uuid
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from fluxprobe.errors import DiskFull, is_disk_full

__all__ = ["Database", "utc_now", "new_id"]

SCHEMA = """
CREATE TABLE IF NOT EXISTS tokens (
    id TEXT PRIMARY KEY, name TEXT NOT NULL, role TEXT NOT NULL, hash TEXT UNIQUE NOT NULL,
    created_utc TEXT NOT NULL, revoked INTEGER NOT NULL DEFAULT 0);
CREATE TABLE IF NOT EXISTS datasets (
    id TEXT PRIMARY KEY, kind TEXT NOT NULL, path TEXT NOT NULL, owner TEXT NOT NULL,
    owner_id TEXT NOT NULL, source_id TEXT, created_utc TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS runs (
    id TEXT PRIMARY KEY, kind TEXT NOT NULL, state TEXT NOT NULL, owner TEXT NOT NULL,
    owner_id TEXT NOT NULL, params_json TEXT NOT NULL, dataset_id TEXT, error TEXT,
    seq INTEGER NOT NULL, created_utc TEXT NOT NULL, started_utc TEXT, finished_utc TEXT);
CREATE TABLE IF NOT EXISTS jobs (
    id TEXT PRIMARY KEY, kind TEXT NOT NULL, state TEXT NOT NULL, user TEXT NOT NULL,
    user_id TEXT NOT NULL, priority INTEGER NOT NULL, dataset_id TEXT NOT NULL,
    params_json TEXT NOT NULL, estimate_json TEXT, progress REAL NOT NULL DEFAULT 0,
    error TEXT, result_store TEXT, seq INTEGER NOT NULL, created_utc TEXT NOT NULL,
    started_utc TEXT, finished_utc TEXT, start_seq INTEGER);
CREATE INDEX IF NOT EXISTS jobs_state ON jobs(state);
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
"""


def utc_now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds")


def new_id(prefix: str) -> str:
    return f"{prefix}_{uuid.uuid4().hex[:12]}"


def loads(text: str | None) -> Any:
    return None if text is None else json.loads(text)


class Database:
    """A thread-safe wrapper around one SQLite connection."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._lock = threading.RLock()
        self._conn = sqlite3.connect(
            str(self.path), check_same_thread=False, timeout=10, isolation_level=None
        )
        self._conn.row_factory = sqlite3.Row
        with self._lock:
            self._conn.execute("PRAGMA journal_mode=WAL")
            self._conn.execute("PRAGMA synchronous=NORMAL")
            self._conn.executescript(SCHEMA)

    def execute(self, sql: str, params: tuple | dict = ()) -> int:
        """Run one statement; returns the number of changed rows.

        Raises
        ------
        DiskFull
            The database (or its write-ahead log) could not grow: no space left.
        """
        with self._lock:
            try:
                cur = self._conn.execute(sql, params)
            except sqlite3.Error as exc:
                if is_disk_full(exc):
                    raise DiskFull(
                        f"the data disk is full: the database {self.path.name} cannot be written"
                    ) from exc
                raise
            return cur.rowcount

    def all(self, sql: str, params: tuple | dict = ()) -> list[dict]:
        with self._lock:
            return [dict(r) for r in self._conn.execute(sql, params).fetchall()]

    def one(self, sql: str, params: tuple | dict = ()) -> dict | None:
        with self._lock:
            r = self._conn.execute(sql, params).fetchone()
            return dict(r) if r is not None else None

    def next_seq(self, table: str) -> int:
        with self._lock:
            r = self._conn.execute(f"SELECT COALESCE(MAX(seq), 0) + 1 FROM {table}").fetchone()
            return int(r[0])

    def get_meta(self, key: str, default: Any = None) -> Any:
        r = self.one("SELECT value FROM meta WHERE key = ?", (key,))
        return default if r is None else json.loads(r["value"])

    def set_meta(self, key: str, value: Any) -> None:
        self.execute(
            "INSERT INTO meta(key, value) VALUES (?, ?) ON CONFLICT(key) DO UPDATE "
            "SET value = excluded.value",
            (key, json.dumps(value)),
        )

    def close(self) -> None:
        with self._lock:
            self._conn.close()
