from __future__ import annotations

from fastapi import APIRouter, WebSocket

from fluxprobe.errors import AuthenticationError

router = APIRouter(tags=["websocket"])


@router.websocket("/ws")
async def feed(websocket: WebSocket, ticket: str | None = None) -> None:
    """Live feeds (see :mod:`server.ws`); authenticated by ``?ticket=`` from /ws-ticket."""
    fp = websocket.app.state.fp
    try:
        user = fp.tickets.redeem(ticket)
        if not fp.tokens.active(user.id):  # revoked since the ticket was issued
            raise AuthenticationError("invalid or revoked token")
    except AuthenticationError as exc:
        await websocket.accept()
        await websocket.close(code=4401, reason=str(exc))
        return
    await websocket.accept()
    await fp.hub.serve(websocket, user)
