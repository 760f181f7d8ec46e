from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Response

from fluxprobe.contract import JobPublic, QueuePublic, QueueUpdate
from fluxprobe.contract_jobs import JobCreate

from ..deps import Admin, Analyst, AppStateDep

router = APIRouter(tags=["jobs"])


@router.post("/jobs", response_model=JobPublic, status_code=201, operation_id="submit_job")
def submit_job(body: JobCreate, user: Analyst, fp: AppStateDep) -> dict:
    """Queue a job (probe, image or render); refused with 422 — one line, and an
    estimate when over the limits — when malformed or too big."""
    row = fp.queue.create(user, body.job)
    fp.runner.wake()
    return fp.queue.public(row)


@router.get("/jobs/{job_id}", response_model=JobPublic, operation_id="get_job")
def get_job(job_id: str, user: Analyst, fp: AppStateDep) -> dict:
    return fp.queue.public(fp.queue.row(job_id), with_result=True)


@router.delete("/jobs/{job_id}", response_model=JobPublic, operation_id="cancel_job")
async def cancel_job(job_id: str, user: Analyst, fp: AppStateDep) -> dict:
    """Cancel a queued or running job (its owner or an admin)."""
    return await fp.runner.cancel(job_id, user)


@router.get("/queue", response_model=QueuePublic, operation_id="get_queue")
def get_queue(user: Analyst, fp: AppStateDep) -> Response:
    """Running jobs, then queued ones in the order they will run, with their owners."""
    # built and serialized in this worker thread, linear in the jobs (server.jobs)
    return Response(fp.queue.listing_json(), media_type="application/json")


@router.patch("/queue", response_model=QueuePublic, operation_id="update_queue")
def update_queue(body: QueueUpdate, user: Admin, fp: AppStateDep) -> Response:
    """Pause or resume starting jobs (persisted; running jobs go on)."""
    fp.queue.set_paused(body.paused)
    fp.runner.wake()
    return get_queue(user, fp)


@router.get("/history", response_model=list[JobPublic], operation_id="get_history")
def get_history(
    user: Analyst,
    fp: AppStateDep,
    limit: Annotated[int, Query(ge=1, le=10_000, description="newest first, at most")] = 100,
) -> list[dict]:
    """Finished jobs (done, failed, cancelled), newest first."""
    return fp.queue.history(limit)
