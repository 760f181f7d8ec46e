from __future__ import annotations

from fastapi import APIRouter, Request

from fluxprobe.contract import Health

router = APIRouter(tags=["health"])


@router.get("/health", response_model=Health, operation_id="health")
async def health(request: Request) -> dict:
    """Liveness and device state; the one endpoint without a token.

    Async (on the event loop, no thread hop): cheap, and its latency is the loop's.
    """
    fp = request.app.state.fp
    return {"status": "ok", "version": fp.version, "devices": fp.devices_summary()}
