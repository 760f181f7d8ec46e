"""Job kind ``probe``: what ``fluxprobe probe`` does, on the daemon's queue.

:func:`estimate_probe` sizes a request before it is queued (422 when malformed, over
``max_frequencies`` or ``max_runtime_s``: with the estimate); :func:`probe_spec` is the
task's part of the spec (:func:`server.tasks.run_probe_job` runs it).
"""

from __future__ import annotations

from fluxprobe.contract_jobs import ProbeJob
from fluxprobe.errors import InputError, LimitExceeded

from .probe_request import job_request
from .settings import Settings

__all__ = ["estimate_probe", "probe_spec"]


def estimate_probe(settings: Settings, ds: dict, job: ProbeJob) -> dict:
    """Frequencies, pixels, photons and a runtime estimate of a probe job on dataset ``ds``.

    Raises
    ------
    InputError, PlanError, AliasingError
        A malformed request (422).
    LimitExceeded
        The job would exceed ``max_frequencies`` or ``max_runtime_s`` (422, with the
        estimate).
    """
    request = job_request(settings, job)
    q, w = ds.get("resolution_s"), ds.get("exposure_s")
    if not q or not w:
        raise InputError(f"dataset {ds['id']} has no data yet")
    # an acquisition's photon count also checks windowed bands (a scan's is per pixel:
    # checked when each pixel runs)
    photons = int(ds.get("n_records") or 0)
    per = request.check(q, w, photons if ds["kind"] != "scan" and photons else None)
    # passes over the photons: one per band; an adaptive plan ~8 (coarse, low, fine, combs)
    passes = 8 if request.mode == "adaptive" else max(1, len(request.bands))
    if ds["kind"] == "scan":
        done = ds.get("pixels_done") or 0
        if job.pixels:
            bad = [i for i in job.pixels if not 0 <= i < done]
            if bad:
                raise InputError(f"pixel {bad[0]} not acquired (0..{done - 1} are)")
        n_pix = len(job.pixels) if job.pixels else done
        if n_pix == 0:
            raise InputError(f"dataset {ds['id']} has no acquired pixels yet")
        if job.channel is not None:
            raise InputError(f"dataset {ds['id']} is a scan (one detector channel): drop channel")
    else:
        if job.pixels:
            raise InputError(f"dataset {ds['id']} is an acquisition: drop pixels")
        n_pix = 1
    n = per * n_pix
    if request.mode == "frequencies":
        runtime = photons * per / settings.estimate_rate_photon_freq_per_s
    else:
        runtime = n / settings.estimate_rate_freq_per_s + photons * passes / 1e7
        if request.dead_time_s:
            runtime *= 1.25  # the dead-time solve (probing.scan.DEAD_TIME_SHARE)
    est = {
        "n_frequencies": int(n),
        "n_pixels": int(n_pix),
        "n_photons": photons,
        "runtime_s": float(runtime),
    }
    if n > settings.max_frequencies:
        raise LimitExceeded(
            f"job needs {n:.3g} frequencies ({n_pix} pixel(s) x {per:.3g}), "
            f"more than the limit of {settings.max_frequencies:.3g}; "
            f"estimated {runtime:.3g} s",
            estimate=est,
        )
    if runtime > settings.max_runtime_s:
        raise LimitExceeded(
            f"job would run an estimated {runtime:.3g} s, more than the limit "
            f"of {settings.max_runtime_s:.3g} s",
            estimate=est,
        )
    return est


def probe_spec(settings: Settings, job: ProbeJob) -> dict:
    """The task arguments of a probe job (validated at submission):
    :func:`server.tasks.run_probe_job`'s ``request``, ``pixels`` and ``channel``."""
    return {
        "request": job_request(settings, job).to_dict(),
        "pixels": job.pixels,
        "channel": job.channel,
    }
