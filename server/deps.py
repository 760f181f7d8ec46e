"""Dependencies of the routes: the application state and the authenticated user by role."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Annotated

from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from fluxprobe.errors import PermissionDenied

from .auth import User, role_at_least
from .state import AppState

__all__ = ["AppStateDep", "AnyUser", "Analyst", "Operator", "Admin", "Hardware"]

_bearer = HTTPBearer(auto_error=False, description="API token (fluxprobe token create)")


def get_state(request: Request) -> AppState:
    state: AppState = request.app.state.fp
    return state


AppStateDep = Annotated[AppState, Depends(get_state)]


def current_user(
    request: Request, cred: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]
) -> User:
    token = cred.credentials if cred is not None else None
    return request.app.state.fp.tokens.authenticate(token)


def require(role: str) -> Callable[..., User]:
    def dep(user: Annotated[User, Depends(current_user)]) -> User:
        if not role_at_least(user.role, role):
            raise PermissionDenied(
                f"this needs the {role} role; token {user.name!r} has {user.role!r}"
            )
        return user

    dep.__name__ = f"require_{role}"
    return dep


def hardware_user(
    request: Request, user: Annotated[User, Depends(require("operator"))]
) -> Iterator[User]:
    """An operator who holds (or just took) the hardware lease.

    The lease is taken for the request and given back if the request fails — its body
    invalid (422, raised after this dependency ran), the run refused (422, 409) — so a
    bad request never holds the hardware for ``lease_ttl_s``.
    """
    with request.app.state.fp.lease.hold(user):
        yield user


AnyUser = Annotated[User, Depends(current_user)]
Analyst = Annotated[User, Depends(require("analyst"))]
Operator = Annotated[User, Depends(require("operator"))]
Admin = Annotated[User, Depends(require("admin"))]
Hardware = Annotated[User, Depends(hardware_user)]
