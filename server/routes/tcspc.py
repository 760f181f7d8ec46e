"""The live TCSPC histogram of an acquisition against the laser sync (thin: server.tcspc)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from fluxprobe.contract import ErrorBody, TcspcHistogramPublic

from ..deps import Analyst, AppStateDep
from ..tcspc import acquisition_histogram, dataset_histogram

router = APIRouter(tags=["tcspc"])

Bins = Annotated[int, Query(ge=1, le=65536, description="bins over one laser period")]
Period = Annotated[
    float | None,
    Query(gt=0, description="laser period, s (default: the store's or the lab scene's)"),
]
SyncMarker = Annotated[
    int | None,
    Query(ge=0, le=15, description="0: the sync input; 1–15: marker bit mask (default: auto)"),
]
_RESPONSES = {
    409: {"model": ErrorBody, "description": "no data or no sync edge recorded yet"},
    422: {"model": ErrorBody, "description": "no sync in the store, or the period is unknown"},
}


@router.get(
    "/acquisitions/{acq_id}/histogram",
    response_model=TcspcHistogramPublic,
    operation_id="get_acquisition_histogram",
    responses=_RESPONSES,
)
def get_acquisition_histogram(
    acq_id: str,
    user: Analyst,
    fp: AppStateDep,
    bins: Bins = 250,
    period_s: Period = None,
    sync_marker: SyncMarker = None,
    channel: int | None = None,
) -> dict:
    """TCSPC histogram of the photons an acquisition has stored so far (works while it runs):
    each photon's time after the sync edge before it, modulo the laser period."""
    return acquisition_histogram(
        fp, acq_id, bins=bins, period_s=period_s, sync_marker=sync_marker, channel=channel
    )


@router.get(
    "/datasets/{ds_id}/histogram",
    response_model=TcspcHistogramPublic,
    operation_id="get_dataset_histogram",
    responses=_RESPONSES,
)
def get_dataset_histogram(
    ds_id: str,
    user: Analyst,
    fp: AppStateDep,
    bins: Bins = 250,
    period_s: Period = None,
    sync_marker: SyncMarker = None,
    channel: int | None = None,
) -> dict:
    """TCSPC histogram of an acquisition dataset (a run's or an upload's)."""
    return dataset_histogram(
        fp, ds_id, bins=bins, period_s=period_s, sync_marker=sync_marker, channel=channel
    )
