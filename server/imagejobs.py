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

This module validates a request up front (one line, 422), estimates it, and builds the
task's spec; :mod:`server.tasks` runs it.
"""

from __future__ import annotations

import math
from fractions import Fraction
from pathlib import Path
from typing import TYPE_CHECKING

from fluxprobe.contract import FOREIGN_FIELDS, IMAGE_FIELDS, RENDER_FIELDS
from fluxprobe.errors import InputError, LimitExceeded
from fluxprobe.probing.opencl import require_available as require_opencl

from .probe_request import job_request

if TYPE_CHECKING:
    from fluxprobe.storage.rendering import RenderRequest

__all__ = ["IMAGE_FIELDS", "RENDER_FIELDS", "check_kind_fields", "exact", "estimate_image"]
__all__ += ["estimate_render", "image_spec", "render_spec", "render_request", "render_sources"]
__all__ += ["VIDEO_FILES"]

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
_IMAGE_ENGINES = {"auto": "lattice", "lattice": "lattice", "direct": "direct", "opencl": "opencl"}


def _default(name: str):
    from fluxprobe.contract import JobCreate

    return JobCreate.model_fields[name].get_default(call_default_factory=True)


def check_kind_fields(body: dict) -> None:
    """Refuse fields that belong to another job kind (one line)."""
    kind = body.get("kind", "probe")
    foreign = FOREIGN_FIELDS[kind]
    for name in foreign:
        if name in body and body[name] != _default(name):
            raise InputError(f"{name} is not a field of {kind} jobs")


def exact(value, what: str) -> Fraction:
    """A decimal string or float as an exact Fraction (a float as its shortest decimal)."""
    try:
        v = Fraction(value if isinstance(value, str) else repr(float(value)))
    except (ValueError, ZeroDivisionError, TypeError):
        raise InputError(f"{what} must be a number, got {value!r}") from None
    return v


def _image_params(body: dict) -> dict:
    """The fields of ``image_scan``'s ``ImagePlan`` for this body (as ``fluxprobe image``)."""
    from fluxprobe.probing.plan import parse_band

    given = [body.get("frequencies_hz") is not None, body.get("fundamentals_hz") is not None]
    if sum(given) > 1:
        raise InputError("give only one of frequencies_hz and fundamentals_hz")
    if not any(given) and body.get("fmax_hz") is None and not body.get("bands"):
        raise InputError("an image job needs frequencies_hz, fundamentals_hz, fmax_hz or bands")
    dp = body.get("discovery_pixels")
    if dp is None:
        dp = 1
    if isinstance(dp, int) and dp < 1:
        raise InputError("discovery_pixels must be >= 1")
    engine = _IMAGE_ENGINES.get(body.get("engine") or "auto")
    if engine is None:
        raise InputError(f"engine {body.get('engine')!r} cannot image: lattice, direct, opencl")
    if engine == "opencl":
        require_opencl("engine opencl")
    for name in ("frequencies_hz", "fundamentals_hz", "harmonic_max_hz"):
        v = body.get(name)
        if v is not None and not all(math.isfinite(f) and f >= 0 for f in v):
            raise InputError(f"{name} must be finite and non-negative")
    return {
        "frequencies": body.get("frequencies_hz"),
        "fundamentals": body.get("fundamentals_hz"),
        "discovery_pixels": dp,
        "fmax_hz": body.get("fmax_hz"),
        "bands": [parse_band(b) for b in body["bands"]] if body.get("bands") else None,
        "harmonic_max_hz": body.get("harmonic_max_hz"),
        "cross_orders": int(body.get("cross_orders", 2)),
        "dead_time_s": body.get("dead_time_s"),
        "alignment": body.get("alignment") or "auto",
        "sync_hz": body.get("sync_hz"),
        "marker_mask": int(body.get("marker_mask", 1)),
        "engine": engine,
        "workers": 1,
    }


def estimate_image(settings, ds: dict, body: dict) -> dict:
    """Pixels, frequencies, photons, runtime of an image job on scan dataset ``ds``."""
    if ds["kind"] != "scan":
        raise InputError(f"dataset {ds['id']} is an {ds['kind']}: image jobs need a scan")
    n_pix = int(ds.get("nx") or 0) * int(ds.get("ny") or 0)
    done = int(ds.get("pixels_done") or 0)
    if not ds.get("complete") or done < n_pix:
        raise InputError(f"scan {ds['id']}: only {done} of {n_pix} pixels acquired")
    p = _image_params(body)
    q, w = ds.get("resolution_s"), ds.get("exposure_s")
    if q is None or w is None:
        raise InputError(f"scan {ds['id']}: its tick length or dwell is not recorded")
    nyq = 1 / (2 * q)
    for f in p["frequencies"] or []:
        if f > nyq:
            raise InputError(f"frequency {f:.6g} Hz is above the Nyquist limit {nyq:.4g} Hz")
    dp = p["discovery_pixels"]
    if not isinstance(dp, int):
        bad = [i for i in dp if not 0 <= i < n_pix]
        if bad:
            raise InputError(f"discovery pixel {bad[0]} is not in the scan (0..{n_pix - 1})")
    photons = int(ds.get("n_records") or 0)
    if p["frequencies"] is not None:
        k, disc = len(p["frequencies"]), 0
    else:
        k = 1000  # a lattice or a discovered set: a typical size
        disc = 0
        if p["fundamentals"] is None:
            sub = {"bands": body.get("bands"), "fmax_hz": body.get("fmax_hz")}
            n_disc = dp if isinstance(dp, int) else len(dp)
            disc = job_request(settings, sub).check(q, w) * min(n_disc, n_pix)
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


def _limits(settings, est: dict) -> None:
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


def render_request(body: dict, images: list[str]) -> RenderRequest:
    """The :class:`fluxprobe.storage.rendering.RenderRequest` of a render body (the same
    check ``fluxprobe render`` makes of its options)."""
    from fluxprobe.storage.rendering import parse_render

    def text(v):
        return v if v is None or isinstance(v, str) else repr(float(v))

    if body.get("fps") is None and body.get("zoom") is None:
        raise InputError("a render job needs fps (or zoom)")
    return parse_render(
        images,
        fps=text(body.get("fps")),
        start=text(body.get("start_s", "0")),
        step=text(body.get("step_s")),
        n_frames=int(body.get("n_frames", 10)),
        zoom=body.get("zoom"),
        gains=body.get("gains"),
        method=body.get("method") or "probing",
        bin_s=float(body.get("bin_s", 4e-12)),
        norm=body.get("norm", "max"),
        gamma=float(body.get("gamma", 1 / 2.2)),
        gain=float(body.get("gain", 1.0)),
        cmap=body.get("cmap") or "inferno",
        scale=int(body.get("scale", 8)),
        display_fps=float(body.get("display_fps", 10.0)),
        scale_bar=bool(body.get("scale_bar", True)),
    )


def render_sources(body: dict) -> list[str]:
    """The image jobs a render body renders: ``rgb_image_job_ids`` or ``image_job_id``."""
    rgb = body.get("rgb_image_job_ids")
    if rgb:
        if body.get("image_job_id") not in (None, rgb[0]):
            raise InputError("an RGB render's image_job_id is its red job: drop image_job_id")
        return list(rgb)
    if body.get("gains") is not None:
        raise InputError("gains apply to RGB renders (rgb_image_job_ids) only")
    if not body.get("image_job_id"):
        raise InputError("a render job needs image_job_id (a done image job)")
    return [body["image_job_id"]]


def estimate_render(settings, sources, body: dict) -> dict:
    """Frames x pixels x frequencies of a render of done image jobs ``sources``
    (``[(job row, image store path)]``: one, or three for RGB)."""
    req = render_request(body, [str(p) for _, p in sources])
    est = None
    for image_job, image_path in sources:
        est = _estimate_one(settings, image_job, image_path, body, req)
    if req.rgb:
        from fluxprobe.storage.rendering import check_rgb

        check_rgb([str(p) for _, p in sources])
    if est is None:
        raise InputError("a render needs an image job")
    return est


def _estimate_one(settings, image_job: dict, image_path: Path, body: dict, req) -> dict:
    from fluxprobe.storage.image import open_image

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
    if body.get("method") == "histogram" and not im.fundamentals_hz:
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
    gif = n * n_pix * int(body.get("scale", 8)) ** 2 * 3
    if gif > MAX_GIF_BYTES:
        raise LimitExceeded(
            f"the GIF of {n} frames at scale {body.get('scale', 8)} needs {gif:.3g} bytes, "
            f"more than the limit of {MAX_GIF_BYTES:.3g}: fewer frames or a smaller scale",
            estimate=est,
        )
    _limits(settings, est)
    return est


def image_spec(body: dict) -> dict:
    """The task arguments of an image job (validated at submission)."""
    return {"params": _image_params(body)}


def render_spec(body: dict, results_dir: Path, images: list[dict]) -> dict:
    """The task arguments of a render job: its image stores (``images``: what a worker
    opens, :meth:`server.jobstore.JobStore.image_ref`) and its body's render fields."""
    paths = [str(Path(results_dir) / f"{j}.zarr") for j in render_sources(body)]
    render_request(body, paths)  # checked at submission; again here, cheaply
    return {"images": images, "body": {k: body.get(k) for k in RENDER_FIELDS if k in body}}
