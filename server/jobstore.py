"""Where a job's input and results live for the worker that runs it (the daemon's side).

One setting decides (``job_store_url``, :mod:`server.settings`):

* **None** (the single-machine default, unchanged): the worker is in this process or on
  this machine; it reads the dataset's store in the data dir and writes
  ``<data_dir>/results/<job>.zarr`` (or ``.video``) and ``<job>.json`` itself.
* **an fsspec URL** (``s3://bucket/prefix`` via s3fs, any S3-compatible store such as
  MinIO; ``file:///dir`` on a filesystem every worker mounts): the worker shares nothing
  with the daemon but the network and this store.

  - Inputs: before a job is sent, the dataset's store is copied once per commit to
    ``<url>/inputs/<dataset>/<commit>/<dataset>.zarr`` (:func:`storage.remote.put_tree`,
    object by object, the commit record first) and marked complete (``STAGED``, written
    last); the job carries that URL, never a path.  An image job's store, the input of a
    render job, is read where its job left it.
  - Results: each attempt of a job writes under ``<url>/jobs/<job>/<attempt>/`` and
    writes ``COMMITTED`` last (:mod:`server.tasks`).  When the job's future returns, the
    daemon copies that attempt's files into ``<data_dir>/results`` (into a hidden folder,
    then renamed into place), so the routes serve them exactly as in the local case; the
    attempts that did not win (a worker killed half-way) are deleted.  Nothing without
    ``COMMITTED``, and nothing the future did not return, is ever served.

Credentials are never part of a job: the store's non-secret options
(``job_store_options``) travel with it, the keys come from each process's environment.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
from pathlib import Path
from typing import TYPE_CHECKING

from fluxprobe.storage import remote

if TYPE_CHECKING:
    from .settings import Settings

__all__ = ["JobStore", "COMMITTED", "STAGED"]

log = logging.getLogger(__name__)

COMMITTED = "COMMITTED"
STAGED = "STAGED"


def _commit_id(local: Path) -> str:
    """A short digest of the store's commit record (a file: its size and mtime)."""
    h = hashlib.sha256()
    if local.is_dir():
        h.update((local / "zarr.json").read_bytes())
    else:
        st = local.stat()
        h.update(f"{st.st_size}:{st.st_mtime_ns}".encode())
    return h.hexdigest()[:16]


class JobStore:
    """The job store of the settings: the data dir (``remote`` False) or a URL."""

    def __init__(self, settings: Settings, results_dir: Path) -> None:
        self.url = settings.job_store_url
        self.options = dict(settings.job_store_options)
        self.results_dir = Path(results_dir)

    @property
    def remote(self) -> bool:
        return self.url is not None

    def _ref(self, url: str) -> dict:
        return {"url": url, "options": self.options}

    # ------------------------------------------------------------------ inputs
    def input_ref(self, key: str, local: str | Path) -> dict:
        """What a worker opens for the store at ``local``: ``{"path"}`` (local) or
        ``{"url", "options"}`` (staged to the store first; blocking: call in a thread)."""
        local = Path(local)
        if not self.remote:
            return {"path": str(local)}
        assert self.url is not None  # a remote store's
        base = remote.join(self.url, "inputs", key, _commit_id(local))
        dest = remote.join(base, local.name)
        marker = remote.join(base, STAGED)
        if not remote.has_marker(marker, self.options):
            n = remote.put_tree(local, dest, self.options)
            remote.put_marker(marker, json.dumps({"bytes": n, "name": local.name}), self.options)
            log.info("staged %s (%d bytes) for remote workers", local.name, n)
        return self._ref(dest)

    def image_ref(self, image_job_id: str) -> dict:
        """The image store of a done image job, for a render job."""
        name = f"{image_job_id}.zarr"
        if not self.remote:
            return {"path": str(self.results_dir / name)}
        attempt = self.committed(image_job_id)
        if attempt is None:  # e.g. done before the store was configured: stage the copy
            return self.input_ref(f"image-{image_job_id}", self.results_dir / name)
        return self._ref(remote.join(attempt, name))

    # ------------------------------------------------------------------ results
    def output_ref(self, job_id: str) -> dict:
        """Where a job's worker leaves its results."""
        if not self.remote:
            return {"dir": str(self.results_dir)}
        assert self.url is not None  # a remote store's
        return self._ref(remote.join(self.url, "jobs", job_id))

    def committed(self, job_id: str) -> str | None:
        """The URL of a committed attempt of ``job_id``, or None."""
        assert self.url is not None  # a remote store's
        fs, root = remote.filesystem(remote.join(self.url, "jobs", job_id), self.options)
        fs.invalidate_cache()
        hits = sorted(fs.glob(f"{root}/*/{COMMITTED}"))
        return fs.unstrip_protocol(hits[0].rsplit("/", 1)[0]) if hits else None

    def install(self, job_id: str, summary: dict) -> dict:
        """Copy a remote attempt's result files into the results dir (atomically: each
        lands complete under its final name) and delete the other attempts; the summary
        with local paths.  Local jobs' summaries are returned as they are."""
        if not self.remote:
            return summary
        attempt = summary["attempt"]
        if not remote.has_marker(remote.join(attempt, COMMITTED), self.options):
            raise RuntimeError(f"job {job_id}: its attempt was not committed")
        tmp = self.results_dir / f".incoming-{job_id}"
        shutil.rmtree(tmp, ignore_errors=True)
        names = list(summary["files"])
        try:
            for name in names:
                remote.get_tree(remote.join(attempt, name), tmp / name, self.options)
            for name in names:  # the store (and video folder) first, the answer last
                final = self.results_dir / name
                if final.is_dir():
                    shutil.rmtree(final)
                os.replace(tmp / name, final)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        self.discard(job_id, keep=attempt)
        out = dict(summary)
        out["result_store"] = str(self.results_dir / summary["result_store"])
        out["result_json"] = str(self.results_dir / summary["result_json"])
        return out

    def discard(self, job_id: str, keep: str | None = None) -> None:
        """Delete a job's attempts in the store but ``keep`` (its served result)."""
        if not self.remote:
            return
        assert self.url is not None  # a remote store's
        fs, root = remote.filesystem(remote.join(self.url, "jobs", job_id), self.options)
        fs.invalidate_cache()
        try:
            attempts = fs.ls(root, detail=False)
        except FileNotFoundError:
            return
        for a in attempts:
            if keep is None or fs.unstrip_protocol(a).rstrip("/") != keep.rstrip("/"):
                try:
                    fs.rm(a, recursive=True)
                except FileNotFoundError:
                    pass
