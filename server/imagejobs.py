"""Job kinds ``image`` and ``render``: what ``fluxprobe image`` / ``fluxprobe render`` do,
on the daemon's queue.

``image`` runs :func:`fluxprobe.storage.imaging.image_scan` on a complete scan dataset
and leaves the image store ``<data_dir>/results/<job>.zarr``; ``render`` runs
:func:`fluxprobe.storage.rendering.render` on done image jobs' stores and leaves
``<data_dir>/results/<job>.video/`` with ``frames.npy`` (raw float64 [N, ny, nx], mean
photons/s) and ``video.gif`` or, for several frame rates, ``sheet.png``
(:func:`fluxprobe.storage.rendering.write_render`, as ``fluxprobe render`` writes them:
the request is the CLI's, :func:`render_request`), downloadable from
``GET /results/{job}/files/{name}``.  ``.mp4`` is not
offered (the daemon does not assume ffmpeg).

This module estimates a typed request (:class:`~fluxprobe.contract_jobs.ImageJob`,
:class:`~fluxprobe.contract_jobs.RenderJob`, :class:`~fluxprobe.contract_jobs.RgbRenderJob`;
422 with one line when it does not fit its inputs) and builds the task's spec;
:mod:`server.tasks` runs it.
"""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

from fluxprobe.contract_jobs import ImageJob, RenderJob, RgbRenderJob
from fluxprobe.errors import InputError, LimitExceeded
from fluxprobe.storage.image import open_image
from fluxprobe.storage.image_request import ImageRequest
from fluxprobe.storage.rendering import RenderRequest, check_rgb, parse_render

from .probe_request import job_request
from .settings import Settings

__all__ = ["exact", "estimate_image", "estimate_render", "image_request", "image_spec"]
__all__ += ["render_spec", "render_request", "render_sources", "VIDEO_FILES"]

#: the files a render job leaves, by the name a client downloads
VIDEO_FILES = {
    "frames.npy": "application/octet-stream",
    "video.gif": "image/gif",
    "sheet.png": "image/png",
}
#: frame values a render may hold in memory (float64: 2 GB)
MAX_RENDER_VALUES = 250_000_000
#: RGB bytes of a render's GIF frames before compression (they are held in memory)
MAX_GIF_BYTES = 1_000_000_000

Render = RenderJob | RgbRenderJob


def exact(value: float | str, what: str) -> Fraction:
    """A decimal string or float as an exact Fraction (a float as its shortest decimal)."""
    try:
        v = Fraction(value if isinstance(value, str) else repr(float(value)))
    except (ValueError, ZeroDivisionError, TypeError):
        raise InputError(f"{what} must be a number, got {value!r}") from None
    return v


def image_request(job: ImageJob) -> ImageRequest:
    """The :class:`~fluxprobe.storage.image_request.ImageRequest` of an image job (built
    where ``fluxprobe image`` builds its own)."""
    return ImageRequest.build(
        names="api",
        frequencies=job.frequencies_hz,
        fundamentals=job.fundamentals_hz,
        discovery_pixels=job.discovery_pixels,
        fmax_hz=job.fmax_hz,
        bands=job.bands or None,
        harmonic_max_hz=job.harmonic_max_hz,
        cross_orders=job.cross_orders,
        dead_time_s=job.dead_time_s,
        alignment=job.alignment,
        sync_hz=job.sync_hz,
        marker_mask=job.marker_mask,
        engine=job.engine,
        workers=1,
    )


def estimate_image(settings: Settings, ds: dict, job: ImageJob) -> dict:
    """Pixels, frequencies, photons, runtime of an image job on scan dataset ``ds``."""
    if ds["kind"] != "scan":
        raise InputError(f"dataset {ds['id']} is an {ds['kind']}: image jobs need a scan")
    n_pix = int(ds.get("nx") or 0) * int(ds.get("ny") or 0)
    done = int(ds.get("pixels_done") or 0)
    if not ds.get("complete") or done < n_pix:
        raise InputError(f"scan {ds['id']}: only {done} of {n_pix} pixels acquired")
    req = image_request(job)
    q, w = ds.get("resolution_s"), ds.get("exposure_s")
    if not q or not w:
        raise InputError(f"scan {ds['id']}: its tick length or dwell is not recorded")
    nyq = 1 / (2 * q)
    for f in req.frequencies or []:
        if f > nyq:
            raise InputError(f"frequency {f:.6g} Hz is above the Nyquist limit {nyq:.4g} Hz")
    dp = req.discovery_pixels
    if not isinstance(dp, int):
        bad = [i for i in dp if not 0 <= i < n_pix]
        if bad:
            raise InputError(f"discovery pixel {bad[0]} is not in the scan (0..{n_pix - 1})")
    photons = int(ds.get("n_records") or 0)
    if req.frequencies is not None:
        k, disc = len(req.frequencies), 0
    else:
        k = 1000  # a lattice or a discovered set: a typical size
        disc = 0
        if req.fundamentals is None:  # the discovery scan: the job's bands or fmax_hz only
            plan = job_request(settings, job, frequencies_hz=None, alpha=None, dead_time_s=None)
            n_disc = dp if isinstance(dp, int) else len(dp)
            disc = plan.check(q, w) * min(n_disc, n_pix)
    runtime = photons * k / settings.estimate_rate_photon_freq_per_s
    runtime += disc / settings.estimate_rate_freq_per_s
    est = {
        "n_frequencies": int(k * n_pix + disc),
        "n_pixels": n_pix,
        "n_photons": photons,
        "runtime_s": float(runtime),
    }
    _limits(settings, est)
    return est


def _limits(settings: Settings, est: dict) -> None:
    if est["n_frequencies"] > settings.max_frequencies:
        raise LimitExceeded(
            f"job needs {est['n_frequencies']:.3g} frequencies, more than the limit of "
            f"{settings.max_frequencies:.3g}; estimated {est['runtime_s']:.3g} s",
            estimate=est,
        )
    if est["runtime_s"] > settings.max_runtime_s:
        raise LimitExceeded(
            f"job would run an estimated {est['runtime_s']:.3g} s, more than the limit "
            f"of {settings.max_runtime_s:.3g} s",
            estimate=est,
        )


def render_request(job: Render, images: list[str]) -> RenderRequest:
    """The :class:`fluxprobe.storage.rendering.RenderRequest` of a render job: the check
    ``fluxprobe render`` makes of its options
    (:func:`~fluxprobe.storage.rendering.parse_render`)."""

    def text(v: float | str | None) -> str | None:
        return v if v is None or isinstance(v, str) else repr(float(v))

    if job.fps is None and job.zoom is None:
        raise InputError("a render job needs fps (or zoom)")
    return parse_render(
        images,
        fps=text(job.fps),
        start=text(job.start_s),
        step=text(job.step_s),
        n_frames=job.n_frames,
        zoom=job.zoom,
        gains=job.gains if isinstance(job, RgbRenderJob) else None,
        method=job.method,
        bin_s=job.bin_s,
        norm=job.norm,
        gamma=job.gamma,
        gain=job.gain,
        cmap=job.cmap,
        scale=job.scale,
        display_fps=job.display_fps,
        scale_bar=job.scale_bar,
    )


def render_sources(job: Render) -> list[str]:
    """The image jobs a render renders: one, or red, green and blue."""
    if isinstance(job, RgbRenderJob):
        return list(job.rgb_image_job_ids)
    return [job.image_job_id]


def estimate_render(settings: Settings, sources: list[tuple[dict, Path]], job: Render) -> dict:
    """Frames x pixels x frequencies of a render of done image jobs ``sources``
    (``[(job row, image store path)]``: one, or three for RGB)."""
    req = render_request(job, [str(p) for _, p in sources])
    ests = [_estimate_one(settings, row, path, job, req) for row, path in sources]
    if req.rgb:
        check_rgb([str(p) for _, p in sources])
    return ests[-1]


def _estimate_one(
    settings: Settings, image_job: dict, image_path: Path, job: Render, req: RenderRequest
) -> dict:
    if image_job["kind"] != "image":
        raise InputError(
            f"job {image_job['id']} is a {image_job['kind']} job: render needs an image job"
        )
    if image_job["state"] != "done":
        raise InputError(f"image job {image_job['id']} is {image_job['state']}, not done")
    try:
        im = open_image(image_path)
    except Exception as exc:
        raise InputError(f"image job {image_job['id']}: its image store is unreadable") from exc
    if job.method == "histogram" and not im.fundamentals_hz:
        raise InputError(
            f"image job {image_job['id']} has no fundamental: the histogram baseline folds "
            "at the fastest one (image with fundamentals_hz)"
        )
    n_pix, k = im.nx * im.ny, int(im.frequencies.size)
    n = req.n_frames * (1 if req.zoom is not None else len(req.fps)) * len(req.images)
    est = {
        "n_frequencies": k,
        "n_pixels": n_pix,
        "n_photons": 0,
        "runtime_s": float(n * n_pix * max(k, 1) / settings.estimate_rate_freq_per_s),
    }
    if n * n_pix > MAX_RENDER_VALUES:
        raise LimitExceeded(
            f"{n} frames of {n_pix} pixels are {n * n_pix:.3g} values, more than the "
            f"limit of {MAX_RENDER_VALUES:.3g}",
            estimate=est,
        )
    gif = n * n_pix * job.scale**2 * 3
    if gif > MAX_GIF_BYTES:
        raise LimitExceeded(
            f"the GIF of {n} frames at scale {job.scale} needs {gif:.3g} bytes, "
            f"more than the limit of {MAX_GIF_BYTES:.3g}: fewer frames or a smaller scale",
            estimate=est,
        )
    _limits(settings, est)
    return est


def image_spec(job: ImageJob) -> dict:
    """The task arguments of an image job (validated at submission)."""
    return {"params": image_request(job).kwargs()}


def render_spec(job: Render, results_dir: Path, images: list[dict]) -> dict:
    """The task arguments of a render job: its image stores (``images``: what a worker
    opens, :meth:`server.jobstore.JobStore.image_ref`) and the job itself."""
    paths = [str(Path(results_dir) / f"{j}.zarr") for j in render_sources(job)]
    render_request(job, paths)  # checked at submission; again here, cheaply
    return {"images": images, "job": job.model_dump(mode="json")}
