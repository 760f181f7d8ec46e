"""The functions a Dask worker runs for a job (importable by any worker).

A task reads its input store by path (the data dir must be shared with an external
cluster), runs the one processing pipeline that ``fluxprobe probe`` runs
(:func:`fluxprobe.storage.pipeline.probe_dataset`), writes a results store (with
provenance) and the RESULT.json-form answer next to it, and returns a small summary.
Between sub-bands and pixels it checks for the file ``cancel_file`` (raising
:class:`~fluxprobe.errors.Cancelled`) and writes ``[done, total]`` (the whole job: scan,
fits, compensation) to ``progress_file``, at most a few times a second.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

__all__ = ["run_probe_job"]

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
