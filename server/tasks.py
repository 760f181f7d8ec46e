"""The functions a Dask worker runs for a job (importable by any worker).

A task runs the one processing pipeline the command line runs
(:func:`fluxprobe.storage.pipeline.probe_dataset` for ``fluxprobe probe``,
:func:`fluxprobe.storage.imaging.image_scan` for ``fluxprobe image``,
:func:`fluxprobe.storage.rendering.render` for ``fluxprobe render``) and returns a small
summary.  What it reads and where it writes come in the spec (:mod:`server.jobstore`):

* ``{"path": ...}`` inputs and ``{"dir": ...}`` output: the single-machine default, the
  data dir read and written in place;
* ``{"url": ..., "options": ...}``: an fsspec URL (``s3://``, ``file://``).  The worker
  copies its input store object by object into a private scratch folder of its own
  (:func:`storage.remote.get_tree`: bounded memory, nothing through the scheduler), runs
  the pipeline there, and uploads the results to ``<url>/<attempt>/`` with
  ``COMMITTED`` written last; a worker killed half-way leaves an attempt without it,
  which is never served.

Progress and cancel go through the Dask scheduler (``spec["signals"]``): the task sets the
distributed ``Variable`` named ``progress`` to ``[done, total, worker]`` (the whole job:
scan, fits, compensation) at most a few times a second, and checks the distributed
``Event`` named ``cancel`` between sub-bands, pixels and frames (raising
:class:`~fluxprobe.errors.Cancelled`), at most every :data:`_POLL_S` seconds.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from fluxprobe import __version__
from fluxprobe.contract_jobs import RenderJobCreate
from fluxprobe.errors import Cancelled
from fluxprobe.probing.pipeline import ProbeRequest
from fluxprobe.storage.imaging import ImagePlan, image_scan
from fluxprobe.storage.pipeline import Selection, probe_dataset, write_probe_results
from fluxprobe.storage.remote import get_tree, join, put_marker, put_tree
from fluxprobe.storage.rendering import render, write_render

from .imagejobs import render_request

if TYPE_CHECKING:
    from distributed import Client, Worker

__all__ = ["run_probe_job", "run_image_job", "run_render_job"]

_POLL_S = 0.25


def _client() -> Client | None:
    """The worker's Dask client, or None outside a worker (a direct call)."""
    try:
        from distributed import get_client, get_worker  # deferred: optional (distributed)

        get_worker()
        return get_client()
    except (ImportError, ValueError):
        return None


def _worker_address() -> str | None:
    try:
        from distributed import get_worker  # deferred: optional (distributed)

        return get_worker().address
    except (ImportError, ValueError):
        return None


class _Signals:
    """Cancellation and progress through the scheduler: the distributed Event
    ``names["cancel"]`` set → stop; the distributed Variable ``names["progress"]`` holds
    ``[done, total, worker]``.  No names, or no worker: both do nothing."""

    def __init__(self, names: dict | None) -> None:
        self._cancel = self._progress = None
        client = _client() if names else None
        if names and client is not None:
            from distributed import Event, Variable  # deferred: heavy (Dask distributed)

            self._cancel = Event(names["cancel"], client=client)
            self._progress = Variable(names["progress"], client=client)
        self.worker = _worker_address()
        self._last_poll = 0.0
        self._stop = False
        self._last_report = 0.0

    def should_stop(self) -> bool:
        now = time.monotonic()
        if self._cancel is not None and now - self._last_poll >= _POLL_S:
            self._last_poll = now
            try:
                self._stop = self._stop or self._cancel.is_set()
            except Exception:  # the scheduler unreachable: its loss ends the job anyway
                pass
        return self._stop

    def report(self, done: int, total: int, force: bool = False) -> None:
        now = time.monotonic()
        if self._progress is not None and (force or now - self._last_report >= _POLL_S):
            self._last_report = now
            try:
                self._progress.set([int(done), int(total), self.worker])
            except Exception:
                pass


def _check_version(spec: dict) -> None:
    """Refuse to run a job of a daemon with another fluxprobe (one line)."""
    want = spec.get("fluxprobe_version")
    if want and want != __version__:
        raise RuntimeError(
            f"worker {_worker_address()} runs fluxprobe {__version__}, the daemon "
            f"{want}: run the daemon's wheel or image on every worker"
        )


class _Workspace:
    """A job's inputs and outputs on this worker (see the module docstring)."""

    def __init__(self, job_id: str, spec: dict) -> None:
        _check_version(spec)
        self.job_id = job_id
        self.output = spec.get("output") or {"dir": spec["result_dir"]}
        self.remote = "url" in self.output
        self.scratch: Path | None = None
        if self.remote:
            from distributed import get_worker  # deferred: heavy (Dask distributed)

            try:
                base = get_worker().local_directory
            except ValueError:
                base = None
            self.scratch = Path(tempfile.mkdtemp(prefix=f"fluxprobe-{job_id}-", dir=base))
            self.out_dir = self.scratch / "out"
        else:
            self.out_dir = Path(self.output["dir"])
        self.out_dir.mkdir(parents=True, exist_ok=True)

    def open(self, ref: dict) -> str:
        """A local path of the input ``ref`` (a URL: copied into the scratch folder)."""
        if "path" in ref:
            return ref["path"]

        name = ref["url"].rstrip("/").rsplit("/", 1)[-1]
        if self.scratch is None:  # a URL input with a local output folder
            self.scratch = Path(tempfile.mkdtemp(prefix=f"fluxprobe-{self.job_id}-"))
        dest = self.scratch / "in" / name
        if not dest.exists():
            get_tree(ref["url"], dest, ref.get("options"))
        return str(dest)

    def finish(self, summary: dict, files: list[str]) -> dict:
        """Hand the results over: local, as they are; remote, uploaded to a fresh attempt
        with ``COMMITTED`` last, their names in the summary (the daemon installs them)."""
        if not self.remote:
            return summary

        url, options = self.output["url"], self.output.get("options")
        attempt = join(url, f"{time.strftime('%Y%m%dT%H%M%S')}-{uuid.uuid4().hex[:8]}")
        for name in files:
            put_tree(self.out_dir / name, join(attempt, name), options)
        put_marker(join(attempt, "COMMITTED"), json.dumps({"files": files}), options)
        return {
            **summary,
            "result_store": Path(summary["result_store"]).name,
            "result_json": Path(summary["result_json"]).name,
            "attempt": attempt,
            "files": files,
        }

    def close(self) -> None:
        if self.scratch is not None:
            shutil.rmtree(self.scratch, ignore_errors=True)

    def __enter__(self) -> _Workspace:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def run_probe_job(job_id: str, spec: dict) -> dict:
    """Run a probe job: :func:`fluxprobe.storage.pipeline.probe_dataset`, the function
    ``fluxprobe probe`` calls, on the job's dataset.

    Parameters
    ----------
    spec : dict
        ``input`` (``{"path"}`` or ``{"url", "options"}``: the dataset's store),
        ``request`` (:meth:`ProbeRequest.to_dict
        <fluxprobe.probing.pipeline.ProbeRequest.to_dict>`), ``pixels``, ``channel``,
        ``output`` (``{"dir"}`` or ``{"url", "options"}``), ``provenance``, ``signals``.

    Returns
    -------
    dict
        ``{"result_store", "result_json", "n_pixels", "n_components", "runtime_s",
        "worker"}`` (remote: also ``attempt`` and ``files``).
    """
    t0 = time.perf_counter()
    sig = _Signals(spec.get("signals"))
    sig.report(0, 1, force=True)
    with _Workspace(job_id, spec) as ws:
        request = ProbeRequest.from_dict(spec["request"])
        res = probe_dataset(
            ws.open(spec["input"]),
            request,
            Selection(pixels=spec.get("pixels"), channel=spec.get("channel")),
            progress=sig.report,
            should_stop=sig.should_stop,
        )
        store = ws.out_dir / f"{job_id}.zarr"
        write_probe_results(store, res, spec.get("provenance", {}), overwrite=True)
        js = ws.out_dir / f"{job_id}.json"
        _write_json(js, res.answer)
        summary = ws.finish(
            {
                "result_store": str(store),
                "result_json": str(js),
                "n_pixels": len(res.results),
                "n_components": sum(len(r["components"]) for r in res.results),
                "runtime_s": time.perf_counter() - t0,
                "worker": sig.worker,
            },
            [store.name, js.name],
        )
    sig.report(1, 1, force=True)
    return summary


def _write_json(path: Path, data: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, allow_nan=False))
    os.replace(tmp, path)


def _finite_max(a: np.ndarray) -> float | None:
    a = np.asarray(a)
    a = a[np.isfinite(a)]
    return float(a.max()) if a.size else None


def _stepper(sig: _Signals, total_extra: int = 1) -> Callable[[int, int], None]:
    """A progress callback that also stops the run when the job is cancelled."""

    def progress(done: int, total: int) -> None:
        if sig.should_stop():
            raise Cancelled("job cancelled")
        sig.report(done, total + total_extra)

    return progress


def run_image_job(job_id: str, spec: dict) -> dict:
    """Run an image job: :func:`fluxprobe.storage.imaging.image_scan`, the function
    ``fluxprobe image`` calls, into ``<job>.zarr`` of its output.

    Parameters
    ----------
    spec : dict
        ``input`` (the scan store), ``params`` (the fields of its ``ImagePlan``),
        ``output``, ``provenance``, ``signals``.
    """
    t0 = time.perf_counter()
    sig = _Signals(spec.get("signals"))
    sig.report(0, 1, force=True)
    with _Workspace(job_id, spec) as ws:
        store = ws.out_dir / f"{job_id}.zarr"
        summary = image_scan(
            ws.open(spec["input"]),
            store,
            ImagePlan(**spec["params"]),
            overwrite=True,
            progress=_stepper(sig),
            provenance={"job": spec.get("provenance", {})},
        )
        summary["image"] = store.name
        js = ws.out_dir / f"{job_id}.json"
        _write_json(js, {"kind": "image", **summary})
        out = ws.finish(
            {
                "result_store": str(store),
                "result_json": str(js),
                "n_pixels": summary["nx"] * summary["ny"],
                "runtime_s": time.perf_counter() - t0,
                "worker": sig.worker,
            },
            [store.name, js.name],
        )
    sig.report(1, 1, force=True)
    return out


def run_render_job(job_id: str, spec: dict) -> dict:
    """Run a render job: :func:`fluxprobe.storage.rendering.render` of the request
    :func:`server.imagejobs.render_request` makes of the job (the one ``fluxprobe render``
    makes of its options), written by :func:`fluxprobe.storage.rendering.write_render` as
    ``<job>.video/frames.npy`` (raw) and ``video.gif`` (one frame rate or a zoom) or
    ``sheet.png`` (several rates) in its output.

    Parameters
    ----------
    spec : dict
        ``images`` (input refs of one image store, or three for RGB), ``job`` (the
        :class:`~fluxprobe.contract_jobs.RenderJob` or ``RgbRenderJob``, as JSON),
        ``output``, ``signals``.
    """
    t0 = time.perf_counter()
    sig = _Signals(spec.get("signals"))
    sig.report(0, 1, force=True)
    with _Workspace(job_id, spec) as ws:
        images = [ws.open(ref) for ref in spec["images"]]
        out_dir = ws.out_dir
        job = RenderJobCreate.model_validate(spec["job"]).root
        req = render_request(job, images)
        done = render(req, progress=_stepper(sig))
        video = out_dir / f"{job_id}.video"
        tmp = out_dir / f"{job_id}.video.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        write_render(done, req, tmp / "frames.npy")
        name = "sheet.png" if len(done.rows) > 1 else "video.gif"
        write_render(done, req, tmp / name)
        shutil.rmtree(video, ignore_errors=True)
        os.replace(tmp, video)
        frames = done.raw()
        js = out_dir / f"{job_id}.json"
        _write_json(
            js,
            {
                "kind": "render",
                "image": Path(images[0]).name,
                "images": [Path(p).name for p in images],
                "fps": ",".join(str(f) for f in req.fps),  # as requested: one or several
                "start_s": ",".join(str(v) for v in req.start),
                "step_s": job.step_s,
                "zoom": job.zoom,
                "n_frames": req.n_frames,
                "method": req.method,
                "shape": list(frames.shape),
                "times_s": [float(t) for t in np.concatenate(done.times)],
                "max_cps": _finite_max(frames),
                "files": sorted(p.name for p in video.iterdir()),
            },
        )
        out = ws.finish(
            {
                "result_store": str(video),
                "result_json": str(js),
                "n_pixels": int(frames.shape[-3] * frames.shape[-2])
                if req.rgb
                else int(frames.shape[-2] * frames.shape[-1]),
                "runtime_s": time.perf_counter() - t0,
                "worker": sig.worker,
            },
            [video.name, js.name],
        )
    sig.report(1, 1, force=True)
    return out


def dask_setup(worker: Worker) -> None:
    """The hook of ``dask worker --preload fluxprobe.server.tasks``. Preloading this module
    imports the three pipelines (at its top) when the worker starts, so that its first job
    does not pay for it; nothing is left to do here."""
