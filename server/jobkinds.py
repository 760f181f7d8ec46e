"""The job kinds, in one place: one entry per kind (its models, estimate, task, results).

A request arrives as a :data:`~fluxprobe.contract_jobs.JobCreate` (one model per kind,
chosen by ``kind``); :func:`kind_of` finds its entry, and everything the queue and the
runner do with a job of that kind goes through the entry:

* ``estimate(queue, job)`` → ``(estimate, dataset_id)``: sizes the request against its
  inputs (422 when it does not fit them, with the estimate when over a limit) and names
  the dataset the job is filed under (a render's: its image job's);
* ``spec(runner, ds, job)`` → ``(task function, the task's part of the spec)``;
* ``result``: what ``GET /results/{id}/...`` serves of a done job: ``"flux"`` (a probe's
  RESULT.json, re-sampled by ``/flux``), ``"files"`` (a render's video files) or
  ``"image"`` (an image store; the summary is in ``GET /jobs/{id}``).

Nothing else in the daemon tells the kinds apart.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Protocol

from pydantic import BaseModel, ValidationError

from fluxprobe.contract_jobs import (
    JOB_KINDS,
    ImageJob,
    JobSpec,
    ProbeJob,
    RenderJob,
    RgbRenderJob,
    error_line,
)
from fluxprobe.errors import InputError

from . import tasks
from .datasets import Datasets
from .imagejobs import estimate_image, estimate_render, image_spec, render_sources, render_spec
from .jobstore import JobStore
from .probejobs import estimate_probe, probe_spec
from .settings import Settings

__all__ = ["JobKind", "KINDS", "kind_of", "stored_job"]

Task = Callable[[str, dict], dict]


class JobQueue(Protocol):
    """What a kind's estimate uses of :class:`server.jobs.JobQueue` (which calls it)."""

    @property
    def settings(self) -> Settings: ...
    @property
    def datasets(self) -> Datasets: ...
    @property
    def results_dir(self) -> Path: ...
    def row(self, job_id: str) -> dict: ...


class JobRunner(Protocol):
    """What a kind's spec uses of :class:`server.jobs.JobRunner` (which calls it)."""

    @property
    def settings(self) -> Settings: ...
    @property
    def queue(self) -> JobQueue: ...
    @property
    def store(self) -> JobStore: ...


@dataclass(frozen=True)
class JobKind:
    """How the daemon handles one job kind."""

    name: str
    models: tuple[type[BaseModel], ...]
    estimate: Callable[[JobQueue, Any], tuple[dict, str]]
    spec: Callable[[JobRunner, dict, Any], tuple[Task, dict]]
    result: Literal["flux", "image", "files"]


def _dataset(queue: JobQueue, job: ProbeJob | ImageJob) -> dict:
    return queue.datasets.public(queue.datasets.row(job.dataset_id))


def _estimate_probe(queue: JobQueue, job: ProbeJob) -> tuple[dict, str]:
    ds = _dataset(queue, job)
    return estimate_probe(queue.settings, ds, job), ds["id"]


def _estimate_image(queue: JobQueue, job: ImageJob) -> tuple[dict, str]:
    ds = _dataset(queue, job)
    return estimate_image(queue.settings, ds, job), ds["id"]


def _estimate_render(queue: JobQueue, job: RenderJob | RgbRenderJob) -> tuple[dict, str]:
    rows = [queue.row(j) for j in render_sources(job)]
    sources = [(r, queue.results_dir / f"{r['id']}.zarr") for r in rows]
    return estimate_render(queue.settings, sources, job), rows[0]["dataset_id"]


def _spec_probe(runner: JobRunner, ds: dict, job: ProbeJob) -> tuple[Task, dict]:
    part = {"input": runner.store.input_ref(ds["id"], ds["path"])}
    return tasks.run_probe_job, {**part, **probe_spec(runner.settings, job)}


def _spec_image(runner: JobRunner, ds: dict, job: ImageJob) -> tuple[Task, dict]:
    part = {"input": runner.store.input_ref(ds["id"], ds["path"])}
    return tasks.run_image_job, {**part, **image_spec(job)}


def _spec_render(runner: JobRunner, ds: dict, job: RenderJob | RgbRenderJob) -> tuple[Task, dict]:
    images = [runner.store.image_ref(j) for j in render_sources(job)]
    return tasks.run_render_job, render_spec(job, runner.queue.results_dir, images)


#: every job kind the daemon runs, by ``kind``
KINDS: dict[str, JobKind] = {
    "probe": JobKind("probe", JOB_KINDS["probe"], _estimate_probe, _spec_probe, "flux"),
    "image": JobKind("image", JOB_KINDS["image"], _estimate_image, _spec_image, "image"),
    "render": JobKind("render", JOB_KINDS["render"], _estimate_render, _spec_render, "files"),
}


def kind_of(job: JobSpec) -> JobKind:
    """The entry of a job model."""
    return KINDS[job.kind]


def stored_job(kind: str, params_json: str | None) -> JobSpec:
    """The job model of a stored row (its ``params_json``).

    Rows written before the jobs were typed hold every field of every kind (the others'
    unset or at their defaults, as the daemon checked then): each model of the kind, the
    last first (an RGB render before a render of one image), keeps its own fields.
    """
    params = {k: v for k, v in json.loads(params_json or "{}").items() if v is not None}
    errors: list = []
    for model in reversed(KINDS[kind].models):
        names = set()
        for name, f in model.model_fields.items():
            names.add(name)
            names.update(getattr(f.validation_alias, "choices", None) or [])
        try:
            job = model.model_validate({k: v for k, v in params.items() if k in names})
            return job  # type: ignore[return-value]  # a model of KINDS[kind]: a JobSpec
        except ValidationError as exc:
            errors = exc.errors()
    raise InputError(f"stored {kind} job: {error_line(errors)}")
