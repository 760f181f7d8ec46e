from __future__ import annotations

from fastapi import APIRouter, Request

from fluxprobe.contract import Health

router = APIRouter(tags=["health"])


@router.get("/health", response_model=Health, operation_id="health")
def health(request: Request) -> dict:
    """Liveness and device state; the one endpoint without a token."""
    fp = request.app.state.fp
    return {"status": "ok", "version": fp.version, "devices": fp.devices_summary()}
