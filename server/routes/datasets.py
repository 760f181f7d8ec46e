from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, Response

from fluxprobe.contract import DatasetPublic

from ..deps import Analyst, AppStateDep

router = APIRouter(tags=["datasets"])


@router.get("/datasets", response_model=list[DatasetPublic], operation_id="list_datasets")
def list_datasets(user: Analyst, fp: AppStateDep) -> list[dict]:
    return [fp.datasets.public(r) for r in fp.datasets.list_rows()]


@router.get("/datasets/{ds_id}", response_model=DatasetPublic, operation_id="get_dataset")
def get_dataset(ds_id: str, user: Analyst, fp: AppStateDep) -> dict:
    return fp.datasets.public(fp.datasets.row(ds_id))


@router.get(
    "/datasets/{ds_id}/ticks",
    operation_id="get_ticks",
    responses={200: {"content": {"application/octet-stream": {}}}},
)
def get_ticks(
    ds_id: str,
    user: Analyst,
    fp: AppStateDep,
    format: Literal["npy", "ptu"] = "npy",
    pixel: int | None = None,
    channel: int | None = None,
) -> Response:
    """Photon ticks (int64) of an acquisition or of one scan pixel, as .npy or PicoHarp T2 .ptu."""
    data = fp.datasets.ticks(ds_id, format, pixel, channel)
    name = f"{ds_id}{'' if pixel is None else f'-{pixel}'}.{format}"
    return Response(
        data,
        media_type="application/octet-stream",
        headers={"Content-Disposition": f'attachment; filename="{name}"'},
    )


@router.delete("/datasets/{ds_id}", status_code=204, operation_id="delete_dataset")
def delete_dataset(ds_id: str, user: Analyst, fp: AppStateDep) -> None:
    """Delete a dataset (its owner or an admin)."""
    fp.datasets.delete(ds_id, user, fp.runs.busy_datasets() | fp.queue.busy_datasets())
