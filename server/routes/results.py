"""Results: a probe result's flux re-sampled on a window (the console's "microscope in
time"), and the files a job leaves for download (a render job's frames and video)."""

from __future__ import annotations

from collections import OrderedDict

from fastapi import APIRouter, Query
from fastapi.responses import FileResponse

from fluxprobe.contract import FluxWindowPublic
from fluxprobe.errors import Conflict, InputError, NotFound
from fluxprobe.probing.flux import FluxFunction, window_means

from ..deps import Analyst, AppStateDep
from ..imagejobs import VIDEO_FILES
from ..jobkinds import KINDS

router = APIRouter(tags=["results"])

#: (job, finished_utc, pixel) -> (flux, exposure): a zooming viewer asks for one result
#: many times a second, and a done job's result never changes
_FLUX_CACHE: OrderedDict[tuple, tuple] = OrderedDict()
_CACHE_SIZE = 16


def pixel_result(result: dict, pixel: int | None) -> dict:
    """The RESULT of one pixel: the job's own for an acquisition, ``results[i]`` for a scan."""
    if "results" not in result:
        if pixel is not None:
            raise InputError("pixel= is only for scan results")
        return result
    pixels = list(result.get("pixels", []))
    if pixel is None:
        if len(pixels) != 1:
            raise InputError(f"a scan result: give pixel= (one of {len(pixels)} probed pixels)")
        pixel = pixels[0]
    if pixel not in pixels:
        raise NotFound(f"pixel {pixel} was not probed in this result")
    return result["results"][pixels.index(pixel)]


@router.get(
    "/results/{job_id}/flux", response_model=FluxWindowPublic, operation_id="get_result_flux"
)
def get_result_flux(
    job_id: str,
    user: Analyst,
    fp: AppStateDep,
    t0: str = Query("0", description="window start, s from tick 0 (decimal string, exact)"),
    t1: str | None = Query(None, description="window end, s (default: the exposure)"),
    n: int = Query(1024, ge=1, le=65536, description="frames in the window"),
    pixel: int | None = Query(None, description="scan pixel (scan results)"),
    sharp: bool = Query(False, description="the components' plain sum (may ring below zero)"),
) -> dict:
    """Exact frame means of the result's flux over ``n`` equal frames of ``[t0, t1]``: the
    flux under non-negative kernels (:mod:`probing.display`), or with ``sharp`` the plain
    sum of the components."""
    row = fp.queue.row(job_id)
    key = (job_id, row["finished_utc"], pixel)
    if key in _FLUX_CACHE:
        _FLUX_CACHE.move_to_end(key)
        flux, exposure = _FLUX_CACHE[key]
    else:
        if KINDS[row["kind"]].result != "flux":
            raise InputError(f"job {job_id} is a {row['kind']} job: flux is for probe results")
        job = fp.queue.public(row, with_result=True)
        if job["state"] != "done" or not job.get("result"):
            raise Conflict(f"job {job_id} has no result (state {job['state']})")
        res = pixel_result(job["result"], pixel)
        flux, exposure = FluxFunction.from_result(res), res.get("exposure")
        _FLUX_CACHE[key] = (flux, exposure)
        while len(_FLUX_CACHE) > _CACHE_SIZE:
            _FLUX_CACHE.popitem(last=False)
    if t1 is None:
        t1 = repr(float(exposure or 0.0))
    dt, means = window_means(flux, t0, t1, n, sharp=sharp)
    sd = flux.noise_sd(None, sharp=sharp, values=means)
    return {
        "job_id": job_id,
        "pixel": pixel,
        "t0": t0,
        "t1": t1,
        "n": n,
        "dt_s": dt,
        "exposure_s": exposure,
        "dc": flux.dc,
        "n_components": flux.n_components,
        "means_cps": means.tolist(),
        "shown": "sharp: may ring below zero" if sharp else flux.label,
        "noise_sd_cps": sd.tolist(),
    }


@router.get(
    "/results/{job_id}/files/{name}",
    operation_id="get_result_file",
    responses={
        200: {"content": {"application/octet-stream": {}, "image/gif": {}, "image/png": {}}}
    },
)
def get_result_file(job_id: str, name: str, user: Analyst, fp: AppStateDep) -> FileResponse:
    """A file of a done render job: ``frames.npy`` (raw float64 [N, ny, nx], photons/s;
    [R, N, ny, nx] for R frame rates; a last axis of 3 for RGB), ``video.gif`` or, for
    several rates, ``sheet.png``.  Readable by every analyst, as every job's result is."""
    row = fp.queue.row(job_id)
    if KINDS[row["kind"]].result != "files":
        raise InputError(f"job {job_id} is a {row['kind']} job: only render jobs have files")
    if row["state"] != "done" or not row["result_store"]:
        raise Conflict(f"job {job_id} has no files (state {row['state']})")
    if name not in VIDEO_FILES:
        raise NotFound(f"job {job_id} has no file {name!r} (it has {', '.join(VIDEO_FILES)})")
    path = fp.queue.results_dir / f"{job_id}.video" / name
    if not path.is_file():
        raise NotFound(f"job {job_id}: {name} is gone from the results")
    return FileResponse(path, media_type=VIDEO_FILES[name], filename=f"{job_id}-{name}")
