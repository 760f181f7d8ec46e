"""The daemon's estimate of a job before it is submitted (what ``POST /jobs`` would queue)."""

from __future__ import annotations

from fastapi import APIRouter

from fluxprobe.contract import JobEstimate
from fluxprobe.contract_jobs import JobCreate

from ..deps import Analyst, AppStateDep

router = APIRouter(tags=["jobs"])


@router.post("/jobs/estimate", response_model=JobEstimate, operation_id="estimate_job")
def estimate_job(body: JobCreate, user: Analyst, fp: AppStateDep) -> dict:
    """Frequencies, pixels, photons and runtime of a job; 422 with the estimate if too big."""
    return fp.queue.estimate(body.job)[0]
