"""Auth and isolation, swept over every endpoint the daemon serves (issue 14).

The routes are read from the application itself, so an endpoint added later without
authentication fails here.  For every HTTP route: no token, a malformed token, a wrong
token and a revoked token are 401; a token whose role is below the route's is 403; the
role a route needs is read from its dependency tree (``require_<role>``,
``hardware_user``) and must be the one this table states, so a route whose guard changes
shows up too.  Objects of another user (datasets, jobs) are 403 for a peer and allowed for
an admin.  WebSocket: no ticket, a used ticket and a ticket of a token revoked after it was
issued are refused with close code 4401.
"""

from __future__ import annotations

import asyncio

import pytest
from fastapi.routing import APIRoute, APIWebSocketRoute

from fluxprobe.contract import API_PREFIX

PUBLIC = {("GET", API_PREFIX + "/health")}  # the only API route anyone may call

# the role each guarded route needs (``any``: every valid token)
ROLE = {
    ("GET", "/whoami"): "any",
    ("POST", "/ws-ticket"): "any",
    ("POST", "/tokens"): "admin",
    ("GET", "/tokens"): "admin",
    ("DELETE", "/tokens/{token_id}"): "admin",
    ("PATCH", "/devices/tdc"): "operator",
    ("PUT", "/devices/galvo/position"): "operator",
    ("POST", "/devices/lease"): "operator",
    ("DELETE", "/devices/lease"): "operator",
    ("POST", "/acquisitions"): "operator",
    ("POST", "/acquisitions/{acq_id}/stop"): "operator",
    ("POST", "/scans"): "operator",
    ("POST", "/scans/{scan_id}/pause"): "operator",
    ("POST", "/scans/{scan_id}/resume"): "operator",
    ("POST", "/scans/{scan_id}/abort"): "operator",
    ("PATCH", "/queue"): "admin",
}
RANK = {"any": 0, "analyst": 1, "operator": 2, "admin": 3}
BELOW = {"operator": "analyst", "admin": "operator"}


def _roles_in(dependant) -> set[str]:
    out = set()
    for d in dependant.dependencies:
        name = getattr(d.call, "__name__", "")
        if name.startswith("require_"):
            out.add(name.removeprefix("require_"))
        elif name == "hardware_user":
            out.add("operator")
        elif name == "current_user":
            out.add("any")
        out |= _roles_in(d)
    return out


def _walk(routes, prefix: str = "", deps: tuple = ()):
    """(full path, route, router-level dependencies), through included routers of any depth."""
    for r in routes:
        ctx = getattr(r, "include_context", None)  # FastAPI ≥ 0.16x keeps includes lazy
        if ctx is not None:
            yield from _walk(
                r.original_router.routes, prefix + ctx.prefix, deps + tuple(ctx.dependencies)
            )
        elif isinstance(r, APIRoute | APIWebSocketRoute):
            yield prefix + r.path, r, deps


def _http_routes(app) -> list[tuple[str, str, str | None]]:
    """(method, path, role needed or None for public) of every API route."""
    out = []
    for path, r, deps in _walk(app.routes):
        if not isinstance(r, APIRoute) or not path.startswith(API_PREFIX):
            continue
        roles = _roles_in(r.dependant)
        for d in deps:
            name = getattr(d.dependency, "__name__", "")
            roles |= {name.removeprefix("require_")} if name.startswith("require_") else set()
        need = max(roles, key=RANK.__getitem__) if roles else None
        for m in sorted(r.methods - {"HEAD", "OPTIONS"}):
            out.append((m, path, need))
    return out


def _call(lab, method: str, path: str, token: str | None, scheme: str = "Bearer"):
    concrete = path
    for name in ("token_id", "scan_id", "ds_id", "job_id", "acq_id", "dataset_id", "name"):
        concrete = concrete.replace("{" + name + "}", "doesnotexist")
    assert "{" not in concrete, f"add the path parameter of {path} to the sweep"
    headers = {"Authorization": f"{scheme} {token}"} if token is not None else {}
    body = {"json": {}} if method in ("POST", "PUT", "PATCH") else {}
    return lab.http.request(method, lab.url + concrete, headers=headers, **body)


@pytest.fixture(scope="module")
def revoked(lab):
    """The secret of an analyst token that was revoked (and the admin client)."""
    from fluxprobe.client.http import Client

    with Client(lab.url, lab.tokens["admin"]) as admin:
        tok = admin.create_token("revoked-analyst", "analyst")
        admin.revoke_token(tok.id)
    return tok.token


def test_every_route_is_guarded_as_stated(lab):
    routes = _http_routes(lab.app)
    assert len(routes) >= 30, routes  # the sweep really sees the daemon's routes
    for method, path, need in routes:
        short = path.removeprefix(API_PREFIX)
        if (method, path) in PUBLIC:
            assert need is None, (method, path)
            continue
        assert need is not None, f"{method} {path} has no authentication"
        assert need == ROLE.get((method, short), "analyst"), (method, path, need)


def test_no_wrong_or_revoked_token_gets_in_anywhere(lab, revoked):
    tried = 0
    for method, path, need in _http_routes(lab.app):
        if need is None:
            continue
        bad = [("Bearer", None), ("Bearer", "fp_" + "A" * 43), ("Bearer", "not a token")]
        bad += [("Basic", "YWRtaW46YWRtaW4="), ("Bearer", revoked)]
        for scheme, token in bad:
            r = _call(lab, method, path, token, scheme)
            assert r.status_code == 401, (method, path, token, r.status_code, r.text)
            assert r.json()["error"] == "AuthenticationError", r.text
            tried += 1
    assert tried >= 150


def test_a_role_below_the_routes_is_403_on_every_route(lab):
    tried = 0
    for method, path, need in _http_routes(lab.app):
        if need not in BELOW:
            continue
        r = _call(lab, method, path, lab.tokens[BELOW[need]])
        assert r.status_code == 403, (method, path, r.status_code, r.text)
        assert r.json()["error"] == "PermissionDenied", r.text
        tried += 1
    assert tried >= 12


def test_the_public_health_route_answers_without_a_token(lab):
    assert lab.http.get(lab.url + API_PREFIX + "/health").status_code == 200


def test_another_users_objects_are_403_for_a_peer_and_open_to_an_admin(lab, clients):
    an, an2 = clients["analyst"], clients["analyst2"]
    op = clients["operator"]
    acq = op.acquire(exposure_s=0.02)
    op.release_lease()
    acq = op.wait_acquisition(acq.id, timeout_s=60)
    ds = acq.dataset_id
    # a job of analyst on the operator's dataset; a peer analyst may not cancel it
    job = an.submit_job(ds, bands=["1000:1001"])
    h2 = {"Authorization": f"Bearer {lab.tokens['analyst2']}"}
    r = lab.http.delete(f"{lab.url}{API_PREFIX}/jobs/{job.id}", headers=h2)
    assert r.status_code in (403, 409), r.text  # 409 only if it already finished
    if r.status_code == 403:
        assert "belongs to 'analyst'" in r.json()["detail"]
    # datasets: a peer may not delete another user's, the admin may
    r = lab.http.delete(f"{lab.url}{API_PREFIX}/datasets/{ds}", headers=h2)
    assert r.status_code == 403 and "belongs to 'operator'" in r.json()["detail"], r.text
    an.wait_job(job.id, timeout_s=60)
    assert an2.dataset(ds).id == ds  # reading is shared: one lab, one archive
    ha = {"Authorization": f"Bearer {lab.tokens['admin']}"}
    assert lab.http.delete(f"{lab.url}{API_PREFIX}/datasets/{ds}", headers=ha).status_code == 204


def _ws_close_code(url: str, ticket: str | None) -> int | None:
    """The close code the daemon answers a WebSocket with, or None if it stays open."""
    import websockets

    async def go():
        q = f"?ticket={ticket}" if ticket is not None else ""
        ws_url = url.replace("http://", "ws://") + API_PREFIX + "/ws" + q
        async with websockets.connect(ws_url) as ws:
            try:
                await asyncio.wait_for(ws.recv(), timeout=2.0)
                await asyncio.wait_for(ws.recv(), timeout=2.0)
            except asyncio.TimeoutError:
                return None
            except websockets.ConnectionClosed as exc:
                return exc.rcvd.code if exc.rcvd else None
        return None

    return asyncio.run(go())


def _ticket(lab, token: str) -> str:
    r = lab.http.post(
        lab.url + API_PREFIX + "/ws-ticket", headers={"Authorization": f"Bearer {token}"}
    )
    assert r.status_code == 200, r.text
    return r.json()["ticket"]


def test_websocket_refuses_no_ticket_a_used_ticket_and_a_revoked_tokens_ticket(lab, clients):
    assert _ws_close_code(lab.url, None) == 4401
    assert _ws_close_code(lab.url, "made-up") == 4401
    t = _ticket(lab, lab.tokens["analyst"])
    assert _ws_close_code(lab.url, t) is None  # a good ticket opens the feed …
    assert _ws_close_code(lab.url, t) == 4401  # … once
    admin = clients["admin"]
    tok = admin.create_token("soon-revoked", "analyst")
    t = _ticket(lab, tok.token)
    admin.revoke_token(tok.id)
    assert _ws_close_code(lab.url, t) == 4401  # revoked after the ticket was issued
