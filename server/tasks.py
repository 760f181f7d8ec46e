"""The functions a Dask worker runs for a job (importable by any worker).

A task reads its input store by path (the data dir must be shared with an external
cluster), runs the probing engines, writes a results store (with provenance) and the
RESULT.json-form answer next to it, and returns a small summary.  Between sub-bands and
pixels it checks for the file ``cancel_file`` (raising :class:`~probing.errors.Cancelled`)
and writes ``[done, total]`` to ``progress_file``, at most a few times a second.
"""

from __future__ import annotations

import json
import math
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


def _probe_stream(stream, spec: dict, sig: _Signals, base: int, total: int) -> dict:
    from fluxprobe.errors import Cancelled

    if sig.should_stop():
        raise Cancelled("job cancelled")
    if spec.get("frequencies_hz"):
        from fluxprobe.probing.scan import oracle_result

        out = oracle_result(stream, spec["frequencies_hz"])
        sig.report(base + len(spec["frequencies_hz"]), total)
    elif spec.get("fmax_hz"):
        from fluxprobe.probing.adaptive import adaptive_fluxrec

        res = adaptive_fluxrec(
            stream,
            float(spec["fmax_hz"]),
            alpha=spec.get("alpha"),
            progress=lambda d, t: sig.report(base + d, total),
            should_stop=sig.should_stop,
        )
        out = res.to_dict()
        out["adaptive"] = res.engine["adaptive"]
    else:
        from fluxprobe.probing.plan import parse_band
        from fluxprobe.probing.scan import fluxrec

        res = fluxrec(
            stream,
            [parse_band(b) for b in spec["bands"]],
            alpha=spec.get("alpha"),
            max_frequencies=spec.get("max_frequencies"),
            progress=lambda d, t: sig.report(base + d, total),
            should_stop=sig.should_stop,
        )
        out = res.to_dict()
    dead = spec.get("dead_time_s")
    if dead and out["components"]:
        from fluxprobe.probing.deadtime import compensate_components

        freqs = [c["frequency"] for c in out["components"]]
        (dc, comps), info = compensate_components(stream, freqs, float(dead))
        by_f = {f: c for f, c in comps}
        kept = []
        for c in out["components"]:
            cc = by_f.get(c["frequency"])
            if cc is None:
                continue
            kept.append({**c, "amplitude": 2 * abs(cc), "phase": math.atan2(cc.imag, cc.real)})
        out.update(dc=float(dc), components=kept, dead_time=info)
    return out


def run_probe_job(job_id: str, spec: dict) -> dict:
    """Run a probe job.

    Parameters
    ----------
    spec : dict
        ``kind`` ("acquisition" | "scan"), ``path`` (input store), ``bands``,
        ``frequencies_hz`` or ``fmax_hz`` (adaptive plan), ``alpha``, ``dead_time_s``,
        ``pixels``, ``channel``,
        ``n_per_pixel`` (frequencies per pixel, for progress), ``max_frequencies``,
        ``result_dir``, ``provenance``, ``cancel_file``, ``progress_file``.

    Returns
    -------
    dict
        ``{"result_store", "result_json", "n_pixels", "n_components", "runtime_s"}``.
    """
    from fluxprobe.storage import open_acquisition, open_scan, write_results

    t0 = time.perf_counter()
    sig = _Signals(spec.get("cancel_file"), spec.get("progress_file"))
    out_dir = Path(spec["result_dir"])
    out_dir.mkdir(parents=True, exist_ok=True)
    per = int(spec.get("n_per_pixel") or 1)
    geometry = {}
    if spec["kind"] == "acquisition":
        stream = open_acquisition(spec["path"]).to_stream(spec.get("channel"))
        sig.report(0, per, force=True)
        results = [_probe_stream(stream, spec, sig, 0, per)]
        answer: object = results[0]
    else:
        scan = open_scan(spec["path"])
        pixels = spec.get("pixels") or list(range(scan.pixels_done))
        total = per * len(pixels)
        sig.report(0, total, force=True)
        results = []
        for k, i in enumerate(pixels):
            r = _probe_stream(scan.pixel_stream(int(i)), spec, sig, k * per, total)
            r.pop("spectrum", None)  # envelopes are for plots of one stream, not per pixel
            results.append(r)
        geometry = {"nx": scan.nx, "ny": scan.ny, "pattern": scan.pattern}
        answer = {**geometry, "pixels": [int(i) for i in pixels], "results": results}
    full = len(results) == geometry.get("nx", 0) * geometry.get("ny", 0)
    store = out_dir / f"{job_id}.zarr"
    prov = {
        **spec.get("provenance", {}),
        "engine": results[0].get("engine") if results else {},
        "method": results[0].get("method") if results else None,
    }
    write_results(
        store, [_for_store(r) for r in results], prov, **(geometry if full else {}), overwrite=True
    )
    js = out_dir / f"{job_id}.json"
    tmp = js.with_name(js.name + ".tmp")
    tmp.write_text(json.dumps(answer, allow_nan=False))
    os.replace(tmp, js)
    sig.report(1, 1, force=True)
    return {
        "result_store": str(store),
        "result_json": str(js),
        "n_pixels": len(results),
        "n_components": sum(len(r["components"]) for r in results),
        "runtime_s": time.perf_counter() - t0,
    }


def _for_store(r: dict) -> dict:
    """A RESULT.json dict as a results-store pixel (nested dicts go as JSON fields)."""
    out = {}
    for k, v in r.items():
        if isinstance(v, dict):
            out[k] = json.dumps(v)
        else:
            out[k] = v
    return out
