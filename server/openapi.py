"""The OpenAPI document declares every error answer the daemon really sends (issue 14).

Every error is an :class:`~fluxprobe.contract.ErrorBody` (``server.errors`` makes it), so
every declared 4xx/5xx below uses that model — never FastAPI's default 422
``HTTPValidationError``, which the daemon does not send.  Which codes a route can answer
is derived from what the route is, not listed by hand per route:

* every route: 400 (a malformed ``Content-Length`` or an unparsable body) and 413 (a
  body over ``max_request_bytes``), both from :class:`server.limits.BodyLimit` and the
  body parser, which run for every route;
* a route that takes parameters or a body: 422 (schema or domain validation);
* a route behind :func:`server.deps.current_user`: 401; behind an operator or admin
  role: 403; behind the hardware lease (:func:`server.deps.hardware_user`): 409;
* a route with a path parameter: 404 (no such object).

What the domain code adds on top (owner checks, state conflicts, device faults) is in
:data:`EXTRA`, keyed by operation id; ``tests/server/test_openapi_errors.py`` checks that
every key names a route.  The WebSocket messages (not an OpenAPI operation) are documented
from :data:`fluxprobe.contract_ws.WS_MESSAGES` in the description and as schemas.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING

from fastapi import APIRouter, FastAPI
from fastapi.openapi.utils import get_openapi
from fastapi.routing import APIRoute

from fluxprobe.contract import ErrorBody
from fluxprobe.contract_ws import WS_MESSAGES

if TYPE_CHECKING:
    from fastapi.dependencies.models import Dependant

__all__ = ["install_openapi", "route_errors", "EXTRA"]

_WHY = {
    400: "malformed request: an invalid Content-Length header or an unparsable body",
    401: "no token, or an unknown or revoked one",
    403: "the token's role may not do this",
    404: "no such object",
    409: "the hardware lease is held by someone else",
    413: "request body larger than max_request_bytes",
    422: "invalid parameters or body (one line naming the field), or over a limit "
    "(with an estimate)",
}

_OWNER = "the object belongs to another user (owner or admin only)"
_DEVICE = {
    503: "the devices are unavailable (worker crashed or a device fault)",
    504: "a device did not answer in time",
}

_HISTOGRAM = (
    "the dataset cannot give a histogram as it is: no data or no sync edge recorded yet, "
    "a closed store without sync edges, a store whose laser period is unknown (pass "
    "period_s), or a scan dataset"
)

#: statuses the domain code adds to what :func:`_derived` finds, by operation id
EXTRA: dict[str, dict[int, str]] = {
    "delete_dataset": {403: _OWNER, 409: "the dataset is in use (being written or queued)"},
    "cancel_job": {403: _OWNER, 409: "the job is already finished"},
    "release_lease": {409: "the hardware lease is held by someone else"},
    "take_lease": {409: "the hardware lease is held by someone else (admins may force)"},
    "get_result_flux": {409: "the job has no result (not done)"},
    "get_result_file": {409: "the job has no files (not done)"},
    "get_acquisition_histogram": {409: _HISTOGRAM},
    "get_dataset_histogram": {409: _HISTOGRAM},
    "stop_acquisition": {409: "the acquisition is not running", **_DEVICE},
    "pause_scan": {409: "the scan is not running", **_DEVICE},
    "resume_scan": {409: "the scan has nothing to resume", **_DEVICE},
    "abort_scan": {409: "the scan is already finished", **_DEVICE},
    "update_tdc": {409: "the devices are busy with a run", **_DEVICE},
    "move_galvo": {409: "the devices are busy with a run", **_DEVICE},
    "submit_job": {404: "no such dataset or image job"},
    "estimate_job": {404: "no such dataset or image job"},
}


def _calls(dependant: Dependant) -> set[str]:
    """Names of every dependency function under ``dependant`` (recursively)."""
    out: set[str] = set()
    for d in dependant.dependencies:
        if d.call is not None:
            out.add(getattr(d.call, "__name__", ""))
        out |= _calls(d)
    return out


def _derived(route: APIRoute) -> dict[int, str]:
    calls = _calls(route.dependant)
    codes = {400: _WHY[400], 413: _WHY[413]}
    d = route.dependant
    if d.path_params or d.query_params or d.body_params or route.body_field is not None:
        codes[422] = _WHY[422]
    if "current_user" in calls:
        codes[401] = _WHY[401]
    if calls & {"require_operator", "require_admin", "hardware_user"}:
        codes[403] = _WHY[403]
    if "hardware_user" in calls:
        codes[409] = _WHY[409]
    if d.path_params:
        codes[404] = _WHY[404]
    return codes


def route_errors(routers: Iterable[APIRouter]) -> dict[str, dict[int, str]]:
    """Operation id -> {status: why} of every error answer of the routes of ``routers``."""
    out = {}
    for router in routers:
        for route in router.routes:
            if isinstance(route, APIRoute) and route.include_in_schema:
                op = route.operation_id or route.name
                out[op] = {**_derived(route), **EXTRA.get(op, {})}
    return out


def _declare(doc: dict, errors: dict[str, dict[int, str]]) -> None:
    """Put the error answers into the generated document ``doc`` (in place)."""
    ref = {"$ref": "#/components/schemas/ErrorBody"}
    for ops in doc.get("paths", {}).values():
        for op in ops.values():
            codes = errors.get(op.get("operationId"), {})
            responses = op.setdefault("responses", {})
            for code, why in sorted(codes.items()):
                have = responses.get(str(code), {})
                responses[str(code)] = {
                    "description": why
                    if have.get("description") in (None, "Validation Error")
                    else have["description"],
                    "content": {"application/json": {"schema": ref}},
                }
    schemas = doc.setdefault("components", {}).setdefault("schemas", {})
    schemas["ErrorBody"] = ErrorBody.model_json_schema()
    for unused in ("HTTPValidationError", "ValidationError"):  # never sent (server.errors)
        schemas.pop(unused, None)


def _ws_description() -> str:
    lines = [
        "",
        "## WebSocket `/api/v1/ws?ticket=T`",
        "",
        "Ticket from `POST /api/v1/ws-ticket` (single use). The client may send "
        '`{"subscribe": [topic, ...]}`. The server sends JSON messages, each with a `type` '
        "(schemas `Ws...` in the components):",
        "",
    ]
    for name, (model, topic) in WS_MESSAGES.items():
        doc = (model.__doc__ or "").strip().splitlines()[0]
        lines.append(f"- `{name}` (topic `{topic or '-'}`): {doc}")
    return "\n".join(lines)


def _galvo_bounds(schemas: dict, limits: tuple[float, float, float, float]) -> None:
    """The galvo's travel limits (degrees: x min, x max, y min, y max) as the bounds of
    every galvo target in the request bodies (the daemon refuses a target beyond them)."""
    x = {"minimum": limits[0], "maximum": limits[1]}
    y = {"minimum": limits[2], "maximum": limits[3]}

    def pair(prop: dict, first: dict, second: dict) -> None:
        for branch in prop.get("anyOf", [prop]):
            items = branch.get("prefixItems")
            if items and len(items) == 2:
                items[0].update(first)
                items[1].update(second)

    gp = schemas["GalvoPosition"]["properties"]
    gp["x_deg"].update(x)
    gp["y_deg"].update(y)
    pair(schemas["AcquisitionCreate"]["properties"]["position_deg"], x, y)
    scan = schemas["ScanCreate"]["properties"]
    pair(scan["x_range_deg"], x, x)
    pair(scan["y_range_deg"], y, y)


def _scan_filters(schemas: dict, filters: list[str]) -> None:
    """Only the colour filters the lab can scan through (a simulated scene without colour
    data: none)."""
    for branch in schemas["ScanCreate"]["properties"]["filter"].get("anyOf", []):
        if "enum" in branch:
            branch["enum"] = [f for f in branch["enum"] if f in filters]


def install_openapi(
    app: FastAPI,
    routers: Iterable[APIRouter],
    galvo_limits: tuple[float, float, float, float] | None = None,
    filters: list[str] | None = None,
) -> None:
    """Generate ``app``'s document with every error answer of ``routers`` declared and the
    WebSocket messages listed (``app.openapi`` replaced; the document is built once).

    What the daemon's lab accepts, where its config knows it, bounds the request bodies:
    ``galvo_limits`` (x min, x max, y min, y max degrees: a simulated galvo's; a serial
    galvo reports its own when it connects, ``GET /devices``) every galvo target, and
    ``filters`` a scan's colour filter."""
    errors = route_errors(routers)

    def openapi() -> dict:
        if app.openapi_schema is None:
            doc = get_openapi(
                title=app.title,
                version=app.version,
                description=(app.description or "") + "\n" + _ws_description(),
                routes=app.routes,
            )
            _declare(doc, errors)
            schemas = doc["components"]["schemas"]
            if galvo_limits is not None:
                _galvo_bounds(schemas, galvo_limits)
            if filters is not None:
                _scan_filters(schemas, filters)
            for model, _topic in WS_MESSAGES.values():
                js = model.model_json_schema(ref_template="#/components/schemas/{model}")
                schemas.update(js.pop("$defs", {}))
                schemas[model.__name__] = js
            app.openapi_schema = doc
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
