from __future__ import annotations

from fastapi import APIRouter, Request

from fluxprobe.contract import Health

router = APIRouter(tags=["health"])


@router.get("/health", response_model=Health, operation_id="health")
async def health(request: Request) -> dict:
    """Liveness, free disk space and device state; the one endpoint without a token.

    ``status`` is ``degraded`` (still 200) when the disk is low or full, the device worker
    is not ready, or run states wait to be written; ``problems`` says which.  Async (on
    the event loop, no thread hop): cheap (one ``statvfs``), its latency is the loop's.
    """
    return request.app.state.fp.health()
