from __future__ import annotations

from fastapi import APIRouter

from fluxprobe.contract import DevicesPublic, GalvoPosition, LeasePublic, TdcUpdate

from ..deps import Analyst, AppStateDep, Hardware, Operator

router = APIRouter(tags=["devices"])


@router.get("/devices", response_model=DevicesPublic, operation_id="get_devices")
async def get_devices(user: Analyst, fp: AppStateDep) -> dict:
    return await fp.devices_public()


@router.patch("/devices/tdc", response_model=DevicesPublic, operation_id="update_tdc")
async def update_tdc(body: TdcUpdate, user: Hardware, fp: AppStateDep) -> dict:
    await fp.devices.call("configure", settings=body.model_dump(exclude_none=True))
    return await fp.devices_public()


@router.put("/devices/galvo/position", response_model=DevicesPublic, operation_id="move_galvo")
async def move_galvo(body: GalvoPosition, user: Hardware, fp: AppStateDep) -> dict:
    await fp.devices.call("move", x_deg=body.x_deg, y_deg=body.y_deg)
    return await fp.devices_public()


@router.post("/devices/lease", response_model=LeasePublic, operation_id="take_lease")
def take_lease(user: Operator, fp: AppStateDep, force: bool = False) -> dict:
    """Take (or renew) the hardware lease; admins may ``force`` it from another holder."""
    fp.lease.take(user, force=force)
    lease = fp.lease.public()
    assert lease is not None  # just taken
    return lease


@router.delete("/devices/lease", status_code=204, operation_id="release_lease")
def release_lease(user: Operator, fp: AppStateDep) -> None:
    fp.lease.release(user)
