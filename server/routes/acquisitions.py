from __future__ import annotations

from fastapi import APIRouter

from fluxprobe.contract import AcquisitionCreate, AcquisitionPublic

from ..deps import Analyst, AppStateDep, Hardware

router = APIRouter(tags=["acquisitions"])


@router.post(
    "/acquisitions",
    response_model=AcquisitionPublic,
    status_code=201,
    operation_id="create_acquisition",
)
def create_acquisition(body: AcquisitionCreate, user: Hardware, fp: AppStateDep) -> dict:
    """Queue a photon-stream acquisition on the TDC; returns its handle."""
    return fp.runs.create("acquisition", user, body.model_dump())


@router.get(
    "/acquisitions", response_model=list[AcquisitionPublic], operation_id="list_acquisitions"
)
def list_acquisitions(user: Analyst, fp: AppStateDep) -> list[dict]:
    return fp.runs.list("acquisition")


@router.get(
    "/acquisitions/{acq_id}", response_model=AcquisitionPublic, operation_id="get_acquisition"
)
def get_acquisition(acq_id: str, user: Analyst, fp: AppStateDep) -> dict:
    return fp.runs.public(fp.runs.row(acq_id, "acquisition"))


@router.post(
    "/acquisitions/{acq_id}/stop", response_model=AcquisitionPublic, operation_id="stop_acquisition"
)
async def stop_acquisition(acq_id: str, user: Hardware, fp: AppStateDep) -> dict:
    return await fp.runs.control(acq_id, "acquisition", "stop", user)
