"""The live TCSPC histogram of an acquisition dataset (what ``GET …/histogram`` answers).

Reads the photons and markers committed so far (an :class:`~storage.AcquisitionReader`
opens a store while the run still writes it), picks the sync edges and the laser period,
and folds with :func:`probing.tcspc.tcspc_histogram`.

Sync edges: the TDC's sync-input records (marker code 0) when the store has any, else the
marker records on the simulated lab's divided-sync line (bit
:data:`~probing.simulate.lab.SYNC_MARKER_BITS`); ``sync_marker`` picks explicitly (0: the
sync input, 1–15: a marker bit mask).  Laser period: ``period_s`` if given, else the
store's source file (a PicoQuant import's ``sync_period``), else the simulated lab scene's
laser (``scene.lab`` → its ``sync_hz``); otherwise the request is refused with the reason.

Polling is incremental: a console asks every second, so the counts of each (dataset,
bins, period, sync, channel) are kept and only the photons committed since the last call
are folded.  A photon is folded once the sync edge before it is certain — once a later
edge is committed, or the store is closed — so the sum equals one fold of the whole store.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from fluxprobe.errors import Conflict, FluxprobeError, InputError
from fluxprobe.probing.simulate.lab import SYNC_MARKER_BITS, lab_scene
from fluxprobe.probing.tcspc import tcspc_histogram
from fluxprobe.storage import open_acquisition

if TYPE_CHECKING:
    from .state import AppState

__all__ = ["acquisition_histogram", "dataset_histogram"]

_CACHE_SIZE = 16
_LOCK = threading.Lock()


@dataclass
class _Partial:
    """The fold so far of one histogram: counts of the first ``n_done`` records."""

    counts: np.ndarray
    n_done: int = 0
    n_photons: int = 0
    n_before: int = 0


#: (dataset, bins, period_s, sync_marker, channel) -> its fold so far
_CACHE: OrderedDict[tuple, _Partial] = OrderedDict()


def _period(attrs: dict, period_s: float | None) -> tuple[Fraction | float | str, str]:
    if period_s is not None:
        return period_s, "query"
    src = attrs.get("source_file")
    if isinstance(src, dict) and src.get("sync_period"):
        return str(src["sync_period"]), "store"
    scene = attrs.get("scene")
    if isinstance(scene, dict) and scene.get("lab") and "scene" not in scene:
        try:
            hz = getattr(lab_scene(scene["lab"]), "sync_hz", None)
        except FluxprobeError:
            hz = None
        if hz:
            return 1 / Fraction(repr(float(hz))), "scene"
    raise Conflict(  # the store's: a request with period_s is answered
        "the laser period of this store is unknown (no source-file sync period, no lab "
        "scene with a laser): pass period_s"
    )


def _sync_edges(
    ticks: np.ndarray, codes: np.ndarray, sync_marker: int | None
) -> tuple[np.ndarray, str]:
    codes = np.asarray(codes)
    if sync_marker is None:
        sync_marker = 0 if np.any(codes == 0) else SYNC_MARKER_BITS
    if sync_marker == 0:
        return ticks[codes == 0], "sync input (marker code 0)"
    if not 1 <= sync_marker <= 15:
        raise InputError(
            f"sync_marker must be 0 (sync input) or a marker mask 1–15, got {sync_marker}"
        )
    return ticks[(codes & sync_marker) != 0], f"marker bits {sync_marker}"


def dataset_histogram(
    fp: AppState,
    ds_id: str,
    *,
    bins: int = 250,
    period_s: float | None = None,
    sync_marker: int | None = None,
    channel: int | None = None,
    acquisition_id: str | None = None,
) -> dict:
    """The TCSPC histogram of an acquisition dataset's photons so far (a JSON dict)."""
    row = fp.datasets.row(ds_id)
    if row["kind"] != "acquisition":
        raise Conflict(f"dataset {ds_id} is a {row['kind']}: histograms are of acquisitions")
    path = Path(row["path"])
    if not path.exists():
        raise Conflict(f"dataset {ds_id} holds no data yet (its store is not written)")
    r = open_acquisition(path)  # stores appear whole (built aside, then renamed) or not at all
    mt, mc = r.read_markers()
    sync, what = _sync_edges(mt, mc, sync_marker)
    if sync.size == 0:
        if not r.complete:
            raise Conflict(f"dataset {ds_id}: no sync edges ({what}) recorded yet")
        raise Conflict(  # a state of the store, not of the request
            f"dataset {ds_id} holds no sync edges ({what}; {r.n_markers} marker records): "
            "a TCSPC histogram needs the laser sync"
        )
    period, source = _period(r.attrs, period_s)
    key = (ds_id, int(bins), period_s, sync_marker, channel)
    with _LOCK:
        part = _CACHE.pop(key, None)
        if part is None or part.n_done > r.n_records:
            part = _Partial(np.zeros(int(bins), np.int64))
        _CACHE[key] = part
        while len(_CACHE) > _CACHE_SIZE:
            _CACHE.popitem(last=False)
        ticks = r.read_ticks(part.n_done, r.n_records)
        keep = ticks.size
        if not r.complete:  # fold only photons whose preceding edge is already recorded
            keep = int(np.searchsorted(ticks, sync[-1], side="left"))
        chan = None if channel is None else r.read_channels(part.n_done, part.n_done + keep)
        block = (
            ticks[:keep] if chan is None or channel is None else ticks[:keep][chan == int(channel)]
        )
        h = tcspc_histogram(block, sync, r.resolution, period, bins)
        part.counts += h.counts
        part.n_done += keep
        part.n_photons += h.n_photons
        part.n_before += h.n_before_sync
        counts, n_photons, n_before = part.counts.copy(), part.n_photons, part.n_before
    return {
        "dataset_id": ds_id,
        "acquisition_id": acquisition_id,
        "bins": h.n_bins,
        "counts": counts.tolist(),
        "bin_s": h.bin_s,
        "period_s": h.period_s,
        "period_source": source,
        "sync": what,
        "n_sync": h.n_sync,
        "periods_per_sync": h.periods_per_sync,
        "n_photons": n_photons,
        "n_before_sync": n_before,
        "n_records": r.n_records,
        "exposure_s": r.exposure_s,
        "complete": r.complete,
    }


def acquisition_histogram(fp: AppState, acq_id: str, **kw: Any) -> dict:  # kw: the query's
    """:func:`dataset_histogram` of the dataset an acquisition run writes."""
    run = fp.runs.row(acq_id, "acquisition")
    if not run["dataset_id"]:
        raise Conflict(f"acquisition {acq_id} is {run['state']}: no data yet")
    return dataset_histogram(fp, run["dataset_id"], acquisition_id=acq_id, **kw)
