"""A probe request on a dataset: an acquisition store, a PicoQuant file or a scan store.

:func:`probe_dataset` is what ``fluxprobe probe STORE`` and every probe job of the daemon
call (:func:`fluxprobe.server.tasks.run_probe_job`): it opens the input, runs
:func:`fluxprobe.probing.pipeline.run_probe` on its stream — or on each chosen pixel of a
scan — and returns the answer in RESULT.json form.  :func:`write_probe_results` keeps that
answer as a results store.

Scans.  Each pixel is its own stream and gets **its own plan**: explicit bands resolve to
the same grids on every pixel (same dwell), while ``fmax_hz`` (adaptive) plans each pixel
from what that pixel holds, so pixels may have different bands (the results store is then
ragged, :mod:`storage.results`).  A pixel without photons has ``dc = 0``, no components
and no bands (``n_timestamps: 0``, a ``note`` says why, ``warnings`` as
:func:`~fluxprobe.probing.pipeline.empty_result` gives them), like any stream without
photons of a known exposure.

The answer of a scan is ``{"nx", "ny", "pattern", "pixels": [index...], "results":
[RESULT...]}``; of anything else, the RESULT.json dict itself.

Work limits.  :func:`check_work` sizes a request before anything is probed with the
estimator the daemon's jobs use (:meth:`ProbeRequest.check`: frequencies per stream, times
the streams) and refuses more than a limit with the estimate; the command line applies it
with :data:`DEFAULT_MAX_FREQUENCIES` unless ``--max-frequencies`` says otherwise.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypedDict

import numpy as np

from fluxprobe.errors import Cancelled, InputError, LimitExceeded
from fluxprobe.probing.pipeline import ProbeRequest, run_probe
from fluxprobe.probing.stream import Stream

from .inputs import PICOQUANT_SUFFIXES, open_input, store_kind
from .layout import SCAN
from .results import write_results
from .scan import ScanReader

if TYPE_CHECKING:
    from fluxprobe.probing.parallel import Executor

__all__ = ["DEFAULT_MAX_FREQUENCIES", "DatasetResult", "Selection", "check_work", "probe_dataset"]
__all__ += ["write_probe_results"]

#: progress units per pixel of a scan (a pixel's own progress is scaled to these)
PIXEL_UNITS = 1000


class _Run(TypedDict):
    """How :func:`probe_dataset` runs each stream (:func:`run_probe`'s keywords)."""

    executor: Executor | None
    progress: Callable[[int, int], None] | None
    should_stop: Callable[[], bool] | None


@dataclass
class DatasetResult:
    """The outcome of :func:`probe_dataset`.

    Attributes
    ----------
    answer : dict
        RESULT.json form: one result, or for a scan ``{nx, ny, pattern, pixels, results}``.
    results : list of dict
        One RESULT.json dict per stream probed (one, or one per chosen pixel).
    geometry : dict or None
        ``{"nx", "ny", "pattern"}`` of a scan.
    pixels : list of int or None
        The scan-order indices probed.
    """

    answer: dict
    results: list[dict]
    geometry: dict | None = None
    pixels: list[int] | None = None

    @property
    def is_scan(self) -> bool:
        return self.geometry is not None


def _is_scan(path: Path) -> bool:
    if path.suffix.lower() in PICOQUANT_SUFFIXES and not path.is_dir():
        return False
    return path.is_dir() and store_kind(path) == SCAN


def _empty_pixel(scan: ScanReader, index: int, request: ProbeRequest) -> dict:
    """A pixel without photons: :func:`run_probe` of a stream without timestamps of the
    dwell time (dc = 0, no components, its warning), and a ``note`` naming the pixel."""
    empty = Stream(np.zeros(0, np.int64), scan.resolution, scan.dwell_ticks * scan.resolution)
    out = run_probe(empty, request)
    out["note"] = f"pixel {index} holds no photons"
    return out


#: The default cap on the frequencies of one command (all streams) or one job: the
#: command line's, and the default of the daemon's ``max_frequencies`` setting
#: (:mod:`fluxprobe.server.settings` imports it from here).
DEFAULT_MAX_FREQUENCIES = 10**10
#: Frequencies per second for the time estimate (the command line's, and the default of
#: the daemon's ``estimate_rate_freq_per_s``).
ESTIMATE_RATE_FREQ_PER_S = 2e8


def check_work(
    request: ProbeRequest,
    resolution_s: float,
    exposure_s: float,
    *,
    limit: float,
    n_streams: int = 1,
    option: str = "--max-frequencies",
    exposure_source: str | None = None,
    n_photons: int | None = None,
) -> dict:
    """The estimate of ``request`` on ``n_streams`` streams of tick ``resolution_s`` and
    exposure ``exposure_s`` (s); LimitExceeded beyond ``limit`` frequencies.

    Returns
    -------
    dict
        ``n_frequencies`` (all streams), ``per_stream``, ``n_streams``, ``runtime_s`` (at
        :data:`ESTIMATE_RATE_FREQ_PER_S`).

    Raises
    ------
    LimitExceeded
        One line: the estimate, the exposure it follows from and ``option`` to raise the
        limit.
    AliasingError, InputError, PlanError
        The request does not fit the streams (with ``n_photons``, a stream's photon count:
        also a windowed band whose window would hold too few photons,
        :meth:`~fluxprobe.probing.pipeline.ProbeRequest.check`).
    """
    per = int(request.check(resolution_s, exposure_s, n_photons))
    n = per * int(n_streams)
    est = {
        "n_frequencies": n,
        "per_stream": per,
        "n_streams": int(n_streams),
        "runtime_s": n / ESTIMATE_RATE_FREQ_PER_S,
    }
    if n > limit:
        streams = f" ({n_streams} streams x {per:.3g})" if n_streams > 1 else ""
        src = f" from {exposure_source}" if exposure_source else ""
        raise LimitExceeded(
            f"the plan needs {n:.3g} frequencies{streams} for an exposure of "
            f"{float(exposure_s):.6g} s{src} (an estimated {est['runtime_s']:.3g} s), more "
            f"than the limit of {limit:.3g}; raise it with {option} {n:.3g}",
            estimate=est,
        )
    return est


@dataclass(frozen=True)
class Selection:
    """Which streams of a dataset :func:`probe_dataset` probes, and how it reads them.

    Attributes
    ----------
    pixels : sequence of int, optional
        Scan pixels (scan order) to probe; default every acquired pixel.  Refused for
        anything but a scan.
    channel : int, optional
        Detector channel (acquisitions and files); refused for scans (one channel).
    chunk_photons : int, optional
        The streams' chunk setting (:mod:`fluxprobe.probing.stream`): longer streams are
        read and probed chunk by chunk.
    """

    pixels: Sequence[int] | None = None
    channel: int | None = None
    chunk_photons: int | None = None


def probe_dataset(
    path: str | Path,
    request: ProbeRequest,
    selection: Selection | None = None,
    *,
    executor: Executor | None = None,
    progress: Callable[[int, int], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    max_frequencies: int | None = None,
) -> DatasetResult:
    """Run ``request`` on the stream(s) of a dataset.

    Parameters
    ----------
    path : str or Path
        An acquisition store, a ``.ptu``/``.pt2``/``.pt3`` file or a scan store.
    request : ProbeRequest
    selection : Selection, optional
        Pixels, channel, chunk size (default: every pixel, or the detector's stream).
    executor, should_stop
        As for :func:`~fluxprobe.probing.pipeline.run_probe`.
    progress : callable(done, total), optional
        One stream: :func:`run_probe`'s own units; a scan: :data:`PIXEL_UNITS` per pixel.
        Monotone, ending at the total.
    max_frequencies : int, optional
        Refuse (:func:`check_work`) before probing when the whole dataset's plan has more
        frequencies.

    Raises
    ------
    InputError, StorageError
        A bad selection or an unreadable input; the request's own errors.
    LimitExceeded
        Over ``max_frequencies``.
    Cancelled
    """
    path = Path(path)
    sel = selection or Selection()
    run = _Run(executor=executor, progress=progress, should_stop=should_stop)
    if not _is_scan(path):
        if sel.pixels:
            raise InputError(f"{path}: not a scan store: drop pixels")
        stream = open_input(path, channel=sel.channel, chunk_photons=sel.chunk_photons)
        if max_frequencies is not None:
            check_work(
                request,
                stream.resolution_s,
                stream.exposure_s,
                limit=max_frequencies,
                exposure_source=stream.exposure_source,
            )
        out = run_probe(stream, request, **run)
        return DatasetResult(answer=out, results=[out])
    if sel.channel is not None:
        raise InputError(f"{path}: scan stores hold one detector channel (drop channel)")
    scan = ScanReader(path)
    chosen = _chosen_pixels(path, scan, sel.pixels)
    if max_frequencies is not None:
        check_work(
            request,
            scan.resolution_s,
            scan.dwell_ticks * scan.resolution_s,
            limit=max_frequencies,
            n_streams=len(chosen),
            exposure_source="the dwell time",
        )
    results = _probe_pixels(scan, chosen, request, **run)
    if len(chosen) > 1:  # spectra (≤ 1024 points a band) are for plots of one stream
        for r in results:
            r.pop("spectrum", None)
    geometry = {"nx": scan.nx, "ny": scan.ny, "pattern": scan.pattern}
    answer = {**geometry, "pixels": chosen, "results": results}
    return DatasetResult(answer=answer, results=results, geometry=geometry, pixels=chosen)


def _chosen_pixels(path: Path, scan: ScanReader, pixels: Sequence[int] | None) -> list[int]:
    """The acquired pixels to probe (default every one); refuses one not acquired."""
    done = scan.pixels_done
    chosen = [int(i) for i in pixels] if pixels else list(range(done))
    if not chosen:
        raise InputError(f"{path}: no acquired pixels yet")
    bad = [i for i in chosen if not 0 <= i < done]
    if bad:
        raise InputError(f"pixel {bad[0]} not acquired (0..{done - 1} are)")
    return chosen


def _probe_pixels(
    scan: ScanReader,
    chosen: Sequence[int],
    request: ProbeRequest,
    *,
    executor: Executor | None,
    progress: Callable[[int, int], None] | None,
    should_stop: Callable[[], bool] | None,
) -> list[dict[str, Any]]:
    """:func:`run_probe` of each chosen pixel (an empty one answered without probing),
    with :data:`PIXEL_UNITS` of progress per pixel."""
    total = PIXEL_UNITS * len(chosen)
    if progress is not None:
        progress(0, total)
    results = []
    for k, i in enumerate(chosen):
        if should_stop is not None and should_stop():
            raise Cancelled("job cancelled")
        base = k * PIXEL_UNITS

        def pix(d: int, t: int, base: int = base) -> None:
            if progress is not None and t:
                progress(base + min(PIXEL_UNITS, PIXEL_UNITS * d // t), total)

        if scan.pixel_ticks(i).size == 0:
            results.append(_empty_pixel(scan, i, request))
        else:
            stream = scan.pixel_stream(i)
            results.append(
                run_probe(stream, request, executor=executor, progress=pix, should_stop=should_stop)
            )
        if progress is not None:
            progress(base + PIXEL_UNITS, total)
    return results


def _for_store(r: dict) -> dict:
    """A RESULT.json dict as a results-store pixel (nested dicts go as JSON fields)."""
    return {k: json.dumps(v) if isinstance(v, dict) else v for k, v in r.items()}


def write_probe_results(
    path: str | Path, result: DatasetResult, provenance: dict, *, overwrite: bool = False
) -> Path:
    """Keep a :class:`DatasetResult` as a results store (:func:`storage.write_results`).

    The scan geometry is recorded when every pixel of the scan was probed, in scan order.
    Provenance gets ``engine`` and ``method`` of the first result when absent.
    """
    rs = result.results
    geo = result.geometry or {}
    full = bool(geo) and result.pixels == list(range(geo["nx"] * geo["ny"]))
    prov = {
        "engine": rs[0].get("engine") if rs else {},
        "method": rs[0].get("method") if rs else None,
        **provenance,
    }
    return write_results(
        path, [_for_store(r) for r in rs], prov, **(geo if full else {}), overwrite=overwrite
    )
