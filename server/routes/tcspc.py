"""The live TCSPC histogram of an acquisition against the laser sync (thin: server.tcspc)."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Query
from pydantic import BaseModel, Field

from fluxprobe.contract import ErrorBody, TcspcHistogramPublic

from ..deps import Analyst, AppStateDep
from ..tcspc import acquisition_histogram, dataset_histogram

router = APIRouter(tags=["tcspc"])


class HistogramQuery(BaseModel):
    """The query parameters of both histogram routes (defined once)."""

    bins: int = Field(250, ge=1, le=65536, description="bins over one laser period")
    period_s: float | None = Field(
        None, gt=0, description="laser period, s (default: the store's or the lab scene's)"
    )
    sync_marker: int | None = Field(
        None, ge=0, le=15, description="0: the sync input; 1–15: marker bit mask (default: auto)"
    )
    channel: int | None = Field(
        None, ge=0, le=254, description="only the photons of this TDC input (default: all)"
    )


Params = Annotated[HistogramQuery, Query()]

_RESPONSES: dict[int | str, dict[str, Any]] = {
    409: {"model": ErrorBody, "description": "no data or no sync edge recorded yet"},
    422: {"model": ErrorBody, "description": "no sync in the store, or the period is unknown"},
}


@router.get(
    "/acquisitions/{acq_id}/histogram",
    response_model=TcspcHistogramPublic,
    operation_id="get_acquisition_histogram",
    responses=_RESPONSES,
)
def get_acquisition_histogram(acq_id: str, user: Analyst, fp: AppStateDep, q: Params) -> dict:
    """TCSPC histogram of the photons an acquisition has stored so far (works while it runs):
    each photon's time after the sync edge before it, modulo the laser period."""
    return acquisition_histogram(fp, acq_id, **q.model_dump())


@router.get(
    "/datasets/{ds_id}/histogram",
    response_model=TcspcHistogramPublic,
    operation_id="get_dataset_histogram",
    responses=_RESPONSES,
)
def get_dataset_histogram(ds_id: str, user: Analyst, fp: AppStateDep, q: Params) -> dict:
    """TCSPC histogram of an acquisition dataset (a run's or an upload's)."""
    return dataset_histogram(fp, ds_id, **q.model_dump())
