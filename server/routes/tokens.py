from __future__ import annotations

from fastapi import APIRouter

from fluxprobe.contract import TicketPublic, TokenCreate, TokenCreated, TokenPublic, WhoAmI
from fluxprobe.errors import NotFound

from ..deps import Admin, AnyUser, AppStateDep

router = APIRouter(tags=["auth"])


@router.get("/whoami", response_model=WhoAmI, operation_id="whoami")
def whoami(user: AnyUser) -> dict:
    return {"id": user.id, "name": user.name, "role": user.role}


@router.post("/tokens", response_model=TokenCreated, status_code=201, operation_id="create_token")
def create_token(body: TokenCreate, user: Admin, fp: AppStateDep) -> dict:
    row, secret = fp.tokens.create(body.name, body.role)
    return {**row, "token": secret}


@router.get("/tokens", response_model=list[TokenPublic], operation_id="list_tokens")
def list_tokens(user: Admin, fp: AppStateDep) -> list[dict]:
    return fp.tokens.list()


@router.delete("/tokens/{token_id}", status_code=204, operation_id="revoke_token")
def revoke_token(token_id: str, user: Admin, fp: AppStateDep) -> None:
    if not fp.tokens.revoke(token_id):
        raise NotFound(f"no token {token_id!r}")
    fp.hub.revoke(token_id)  # its open WebSocket feeds end now (code 1008)


@router.post("/ws-ticket", response_model=TicketPublic, operation_id="ws_ticket")
def ws_ticket(user: AnyUser, fp: AppStateDep) -> dict:
    """A short-lived, single-use ticket for ``/api/v1/ws?ticket=...``."""
    return fp.tickets.issue(user)
