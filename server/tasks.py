"""The functions a Dask worker runs for a job (importable by any worker).

A task reads its input store by path (the data dir must be shared with an external
cluster), runs the one processing pipeline that ``fluxprobe probe`` runs
(:func:`fluxprobe.storage.pipeline.probe_dataset`), writes a results store (with
provenance) and the RESULT.json-form answer next to it, and returns a small summary.
Between sub-bands and pixels it checks for the file ``cancel_file`` (raising
:class:`~fluxprobe.errors.Cancelled`) and writes ``[done, total]`` (the whole job: scan,
fits, compensation) to ``progress_file``, at most a few times a second.
:func:`run_image_job` and :func:`run_render_job` do the same for ``fluxprobe image`` and
``fluxprobe render`` (:mod:`server.imagejobs`), checking between pixels and frames.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

__all__ = ["run_probe_job", "run_image_job", "run_render_job"]

_POLL_S = 0.25


class _Signals:
    """Cancellation and progress through files beside the results (the data dir is shared
    with every worker anyway): ``<job>.cancel`` exists → stop; ``<job>.progress`` holds
    ``[done, total]``.  Files need no client on the worker, so the task behaves the same
    in-process, in worker processes and on an external cluster."""

    def __init__(self, cancel_file: str | None, progress_file: str | None) -> None:
        self.cancel_file = Path(cancel_file) if cancel_file else None
        self.progress_file = Path(progress_file) if progress_file else None
        self._last_poll = 0.0
        self._stop = False
        self._last_report = 0.0

    def should_stop(self) -> bool:
        now = time.monotonic()
        if self.cancel_file is not None and now - self._last_poll >= _POLL_S:
            self._last_poll = now
            self._stop = self.cancel_file.exists()
        return self._stop

    def report(self, done: int, total: int, force: bool = False) -> None:
        now = time.monotonic()
        if self.progress_file is not None and (force or now - self._last_report >= _POLL_S):
            self._last_report = now
            tmp = self.progress_file.with_name(self.progress_file.name + ".tmp")
            try:
                tmp.write_text(json.dumps([int(done), int(total)]))
                os.replace(tmp, self.progress_file)
            except OSError:
                pass


def run_probe_job(job_id: str, spec: dict) -> dict:
    """Run a probe job: :func:`fluxprobe.storage.pipeline.probe_dataset`, the function
    ``fluxprobe probe`` calls, on the job's dataset.

    Parameters
    ----------
    spec : dict
        ``path`` (input store or file), ``request`` (:meth:`ProbeRequest.to_dict
        <fluxprobe.probing.pipeline.ProbeRequest.to_dict>`), ``pixels``, ``channel``,
        ``result_dir``, ``provenance``, ``cancel_file``, ``progress_file``.

    Returns
    -------
    dict
        ``{"result_store", "result_json", "n_pixels", "n_components", "runtime_s"}``.
    """
    from fluxprobe.probing.pipeline import ProbeRequest
    from fluxprobe.storage.pipeline import probe_dataset, write_probe_results

    t0 = time.perf_counter()
    sig = _Signals(spec.get("cancel_file"), spec.get("progress_file"))
    out_dir = Path(spec["result_dir"])
    out_dir.mkdir(parents=True, exist_ok=True)
    request = ProbeRequest.from_dict(spec["request"])
    sig.report(0, 1, force=True)
    res = probe_dataset(
        spec["path"],
        request,
        pixels=spec.get("pixels"),
        channel=spec.get("channel"),
        progress=sig.report,
        should_stop=sig.should_stop,
    )
    store = out_dir / f"{job_id}.zarr"
    write_probe_results(store, res, spec.get("provenance", {}), overwrite=True)
    js = out_dir / f"{job_id}.json"
    tmp = js.with_name(js.name + ".tmp")
    tmp.write_text(json.dumps(res.answer, allow_nan=False))
    os.replace(tmp, js)
    sig.report(1, 1, force=True)
    return {
        "result_store": str(store),
        "result_json": str(js),
        "n_pixels": len(res.results),
        "n_components": sum(len(r["components"]) for r in res.results),
        "runtime_s": time.perf_counter() - t0,
    }


def _write_json(path: Path, data) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, allow_nan=False))
    os.replace(tmp, path)


def _finite_max(a) -> float | None:
    import numpy as np

    a = np.asarray(a)
    a = a[np.isfinite(a)]
    return float(a.max()) if a.size else None


def _stepper(sig: _Signals, total_extra: int = 1):
    """A progress callback that also stops the run when the job is cancelled."""
    from fluxprobe.errors import Cancelled

    def progress(done: int, total: int) -> None:
        if sig.should_stop():
            raise Cancelled("job cancelled")
        sig.report(done, total + total_extra)

    return progress


def run_image_job(job_id: str, spec: dict) -> dict:
    """Run an image job: :func:`fluxprobe.storage.imaging.image_scan`, the function
    ``fluxprobe image`` calls, into ``<result_dir>/<job>.zarr``.

    Parameters
    ----------
    spec : dict
        ``path`` (scan store), ``params`` (keyword arguments of ``image_scan``),
        ``result_dir``, ``provenance``, ``cancel_file``, ``progress_file``.
    """
    from fluxprobe.storage.imaging import image_scan

    t0 = time.perf_counter()
    sig = _Signals(spec.get("cancel_file"), spec.get("progress_file"))
    out_dir = Path(spec["result_dir"])
    out_dir.mkdir(parents=True, exist_ok=True)
    sig.report(0, 1, force=True)
    store = out_dir / f"{job_id}.zarr"
    summary = image_scan(
        spec["path"],
        store,
        **spec["params"],
        overwrite=True,
        progress=_stepper(sig),
        provenance={"job": spec.get("provenance", {})},
    )
    summary["image"] = store.name
    js = out_dir / f"{job_id}.json"
    _write_json(js, {"kind": "image", **summary})
    sig.report(1, 1, force=True)
    return {
        "result_store": str(store),
        "result_json": str(js),
        "n_pixels": summary["nx"] * summary["ny"],
        "runtime_s": time.perf_counter() - t0,
    }


def run_render_job(job_id: str, spec: dict) -> dict:
    """Run a render job: :func:`fluxprobe.storage.rendering.render` of the request
    :func:`server.imagejobs.render_request` makes of the body (the one ``fluxprobe render``
    makes of its options), written by :func:`fluxprobe.storage.rendering.write_render` as
    ``<result_dir>/<job>.video/frames.npy`` (raw) and ``video.gif`` (one frame rate or a
    zoom) or ``sheet.png`` (several rates).

    Parameters
    ----------
    spec : dict
        ``images`` (one image store, or three for RGB), ``body`` (the job's render
        fields), ``result_dir``, signal files.
    """
    import shutil

    import numpy as np

    from fluxprobe.storage.rendering import render, write_render

    from .imagejobs import render_request

    t0 = time.perf_counter()
    sig = _Signals(spec.get("cancel_file"), spec.get("progress_file"))
    out_dir = Path(spec["result_dir"])
    sig.report(0, 1, force=True)
    req = render_request(spec["body"], spec["images"])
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
    body = spec["body"]
    js = out_dir / f"{job_id}.json"
    _write_json(
        js,
        {
            "kind": "render",
            "image": Path(spec["images"][0]).name,
            "images": [Path(p).name for p in spec["images"]],
            "fps": ",".join(str(f) for f in req.fps),  # as requested: one or several
            "start_s": ",".join(str(v) for v in req.start),
            "step_s": body.get("step_s"),
            "zoom": body.get("zoom"),
            "n_frames": req.n_frames,
            "method": req.method,
            "shape": list(frames.shape),
            "times_s": [float(t) for t in np.concatenate(done.times)],
            "max_cps": _finite_max(frames),
            "files": sorted(p.name for p in video.iterdir()),
        },
    )
    sig.report(1, 1, force=True)
    return {
        "result_store": str(video),
        "result_json": str(js),
        "n_pixels": int(frames.shape[-3] * frames.shape[-2])
        if req.rgb
        else int(frames.shape[-2] * frames.shape[-1]),
        "runtime_s": time.perf_counter() - t0,
    }
