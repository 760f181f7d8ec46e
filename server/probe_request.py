"""The probing request of a job body: one function, for probe jobs and image discovery.

Its own module so that :mod:`server.jobs` and :mod:`server.imagejobs` share it without
importing each other.
"""

from __future__ import annotations

from fluxprobe.probing.pipeline import ProbeRequest

from .settings import Settings

__all__ = ["job_request"]


def job_request(settings: Settings, body: dict):
    """The :class:`~fluxprobe.probing.pipeline.ProbeRequest` of a job body (validated in
    the one place the CLI's requests are, with the API's parameter names); the daemon's
    ``max_frequencies`` caps a plan per stream."""
    return ProbeRequest.build(
        names="api",
        bands=body.get("bands") or None,
        fmax_hz=body.get("fmax_hz"),
        exhaustive=bool(body.get("exhaustive")),
        frequencies_hz=body.get("frequencies_hz") or None,
        alpha=body.get("alpha"),
        dead_time_s=body.get("dead_time_s"),
        eps=body.get("eps"),
        engine=body.get("engine"),
        precision=body.get("precision"),
        max_frequencies=settings.max_frequencies,
        allow_aliasing=bool(body.get("allow_aliasing")),
    )
