"""The probing request of a job: one function, for probe jobs and image discovery.

Its own module so that :mod:`server.probejobs` and :mod:`server.imagejobs` share it
without importing each other.
"""

from __future__ import annotations

from fluxprobe.contract_jobs import ImageJob, ProbeJob
from fluxprobe.probing.pipeline import ProbeRequest

from .settings import Settings

__all__ = ["job_request"]


def job_request(settings: Settings, job: ProbeJob | ImageJob, **plan: object) -> ProbeRequest:
    """The :class:`~fluxprobe.probing.pipeline.ProbeRequest` of a job (validated in the one
    place the CLI's requests are, :meth:`ProbeRequest.build`, with the API's parameter
    names); the daemon's ``max_frequencies`` caps a plan per stream.  ``plan`` overrides
    the job's frequency plan (an image job's discovery scan: its bands or fmax_hz only)."""
    fields: dict[str, object] = {
        "bands": job.bands or None,
        "fmax_hz": job.fmax_hz,
        "frequencies_hz": job.frequencies_hz or None,
        "alpha": job.alpha,
        "dead_time_s": job.dead_time_s,
        "eps": job.eps,
    }
    if isinstance(job, ProbeJob):
        fields |= {
            "exhaustive": job.exhaustive,
            "engine": job.engine,
            "precision": job.precision,
            "allow_aliasing": job.allow_aliasing,
        }
    fields |= plan
    return ProbeRequest.build(names="api", max_frequencies=settings.max_frequencies, **fields)
