from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, Request, Response
from fastapi.responses import StreamingResponse
from starlette.concurrency import run_in_threadpool

from fluxprobe.contract import DatasetPublic, DatasetUpload, ErrorBody
from fluxprobe.errors import InputError
from fluxprobe.storage.ingest import stream_file_type

from ..deps import Analyst, AppStateDep
from ..uploads import receive_upload

router = APIRouter(tags=["datasets"])

_UPLOAD_FORM = {
    "requestBody": {
        "required": True,
        "content": {"multipart/form-data": {"schema": DatasetUpload.model_json_schema()}},
    }
}


def _seconds(text: str | None, what: str) -> float | None:
    if not text:
        return None
    try:
        return float(text)
    except ValueError:
        raise InputError(f"{what} must be a number of seconds, got {text!r}") from None


@router.post(
    "/datasets",
    status_code=201,
    response_model=DatasetPublic,
    operation_id="upload_dataset",
    openapi_extra=_UPLOAD_FORM,
    responses={
        413: {"model": ErrorBody, "description": "body larger than max_upload_bytes"},
        422: {"model": ErrorBody, "description": "not a readable, valid photon file"},
    },
)
async def upload_dataset(request: Request, user: Analyst, fp: AppStateDep) -> dict:
    """Upload a photon file as a dataset owned by the caller (analyst, operator, admin).

    Form fields: ``file`` (.ptu/.pt2/.pt3, or .npy of int64 ticks: the type is ``format``
    when given, else the file name's suffix, else what its first bytes say),
    ``resolution_s`` (required for .npy), ``exposure_s`` (optional).  It becomes an
    acquisition dataset that jobs read like any other; a refused file leaves nothing behind.
    """

    got = await receive_upload(
        request,
        fp.datasets.spool,
        fp.settings.max_upload_bytes,
        fields=("resolution_s", "exposure_s", "format"),
    )
    try:
        suffix = stream_file_type(got.filename, got.path, got.fields.get("format") or None)
        row = await run_in_threadpool(
            fp.datasets.add_upload,
            user,
            got.path,
            got.filename,
            resolution_s=got.fields.get("resolution_s") or None,
            exposure_s=_seconds(got.fields.get("exposure_s"), "exposure_s"),
            suffix=suffix,
        )
    finally:
        got.path.unlink(missing_ok=True)
    return await run_in_threadpool(fp.datasets.public, row)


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
    pieces, n_bytes = fp.datasets.ticks(ds_id, format, pixel, channel)
    name = f"{ds_id}{'' if pixel is None else f'-{pixel}'}.{format}"
    return StreamingResponse(  # the pieces are read in a worker thread, one at a time
        pieces,
        media_type="application/octet-stream",
        headers={
            "Content-Disposition": f'attachment; filename="{name}"',
            "Content-Length": str(n_bytes),
        },
    )


@router.delete("/datasets/{ds_id}", status_code=204, operation_id="delete_dataset")
def delete_dataset(ds_id: str, user: Analyst, fp: AppStateDep) -> None:
    """Delete a dataset (its owner or an admin)."""
    fp.datasets.delete(ds_id, user, fp.runs.busy_datasets() | fp.queue.busy_datasets())
