"""The app factory: ``build_app(settings)`` → FastAPI, with a lifespan that owns the
device worker, the hardware queue, the Dask job runner and the WebSocket hub.

::

    from fluxprobe.server import build_app, load_settings
    app = build_app(load_settings(data_dir="lab-data"))   # uvicorn.run(app, ...)

The REST API lives under ``/api/v1`` (OpenAPI at ``/docs``, ``/openapi.json``).  The
browser console (``web/``, static files) is served at ``/`` with its assets under ``/web``;
the Swagger UI and ReDoc assets come from the ``fastapi-offline`` package, so ``/docs``
works on an instrument PC without internet.
"""

from __future__ import annotations

import logging
import mimetypes
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

from fastapi import FastAPI
from fastapi.responses import FileResponse, HTMLResponse
from fastapi.staticfiles import StaticFiles

from fluxprobe import __version__
from fluxprobe.contract import API_PREFIX

from .auth import Lease, Tickets, TokenStore
from .datasets import Datasets
from .db import Database
from .devices import DeviceManager
from .disk import disk_public
from .errors import install_handlers
from .jobs import JobQueue, JobRunner
from .limits import BodyLimit
from .openapi import install_openapi
from .runs import RunManager
from .settings import Settings
from .ws import Hub

__all__ = ["build_app", "AppState", "API_PREFIX"]

log = logging.getLogger(__name__)


def web_dir() -> Path:
    """The console's static files: ``fluxprobe/web`` when installed, ``web/`` in a checkout."""
    import fluxprobe

    pkg = Path(fluxprobe.__file__).resolve().parent
    for d in (pkg / "web", pkg.parent / "web"):
        if (d / "index.html").is_file():
            return d
    raise RuntimeError(f"the web console's files are missing (looked in {pkg / 'web'})")


def _mount_ui(app: FastAPI) -> None:
    """``/`` (the console), ``/web/*`` (its assets), ``/docs`` and ``/redoc`` (offline)."""
    import fastapi_offline
    from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html

    docs_static = Path(fastapi_offline.__file__).parent / "static"
    openapi_url = app.openapi_url or "/openapi.json"  # FastAPI's default; build_app keeps it
    web = web_dir()
    # the console is ES modules, which a browser runs only with a JavaScript MIME type;
    # the platform's table may say otherwise (text/plain from a Windows registry)
    mimetypes.add_type("text/javascript", ".js")
    app.mount("/web", StaticFiles(directory=web), name="web")
    app.mount("/docs-assets", StaticFiles(directory=docs_static), name="docs-assets")

    @app.get("/", include_in_schema=False)
    def console() -> FileResponse:
        return FileResponse(web / "index.html", media_type="text/html")

    @app.get("/docs", include_in_schema=False)
    def swagger() -> HTMLResponse:
        return get_swagger_ui_html(
            openapi_url=openapi_url,
            title=f"{app.title} API",
            swagger_js_url="/docs-assets/swagger-ui-bundle.js",
            swagger_css_url="/docs-assets/swagger-ui.css",
            swagger_favicon_url="/docs-assets/favicon.png",
            swagger_ui_parameters={"validatorUrl": None},
        )

    @app.get("/redoc", include_in_schema=False)
    def redoc() -> HTMLResponse:
        return get_redoc_html(
            openapi_url=openapi_url,
            title=f"{app.title} API",
            redoc_js_url="/docs-assets/redoc.standalone.js",
            redoc_favicon_url="/docs-assets/favicon.png",
            with_google_fonts=False,
        )


class AppState:
    """Everything the routes reach, built from the settings (``app.state.fp``)."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self.version = __version__
        settings.data_dir.mkdir(parents=True, exist_ok=True)
        self.db = Database(settings.db_path)
        self.tokens = TokenStore(self.db)
        self.lease = Lease(settings.lease_ttl_s)
        self.tickets = Tickets(settings.ws_ticket_ttl_s)
        self.hub = Hub(
            settings.ws_max_rate_hz,
            settings.ws_buffer_messages,
            still_valid=lambda user: self.tokens.active(user.id),
            recheck_s=settings.ws_auth_recheck_s,
        )
        self.datasets = Datasets(self.db, settings.data_dir)
        self.devices = DeviceManager(settings, self._on_device_event)
        self.runs = RunManager(self.db, self.datasets, self.devices, self.hub, self.disk)
        self.queue = JobQueue(self.db, self.datasets, settings)
        self.runner = JobRunner(self.queue, settings, self.hub)

    def _on_device_event(self, ev: dict) -> None:
        self.runs.on_event(ev)

    def disk(self) -> dict:
        """Free space under ``data_dir`` (:class:`fluxprobe.contract.DiskPublic`)."""
        s = self.settings
        return disk_public(s.data_dir, s.disk_reserve_bytes, s.disk_full_bytes)

    def health(self) -> dict:
        """``/health``: ``degraded`` with the reasons when the disk is low or full, the
        device worker is not ready or busy, or run states wait to be written."""
        disk = self.disk()
        problems = []
        if disk["state"] != "ok":
            problems.append(
                f"disk {disk['state']}: {disk['free_bytes']} bytes free "
                f"(reserve {disk['reserve_bytes']}, full at {disk['full_bytes']})"
            )
        w = self.devices.public()
        if self.settings.devices_enabled and w["state"] not in ("ready", "busy"):
            why = f": {w['last_error']}" if w["last_error"] else ""
            problems.append(f"device worker {w['state']}{why}")
        unsaved = self.runs.unsaved_public()
        if unsaved:
            problems.append(
                f"{len(unsaved)} run state(s) not yet written to the database "
                f"({', '.join(unsaved)}); the queue waits"
            )
        return {
            "status": "degraded" if problems else "ok",
            "version": self.version,
            "problems": problems,
            "disk": disk,
            "devices": self.devices_summary(),
        }

    def devices_summary(self) -> dict:
        w = self.devices.public()
        out = {"worker": w["state"], "crashes": w["crashes"]}
        if w["last_error"]:
            out["last_error"] = w["last_error"]
        if self.devices.info:
            out["tdc"] = self.devices.info.get("tdc", {}).get("kind")
            out["galvo"] = self.devices.info.get("galvo", {}).get("kind")
        return out

    async def devices_public(self) -> dict:
        out: dict[str, Any] = {
            "worker": self.devices.public(),
            "lease": self.lease.public(),
            "busy_run_id": self.runs.current,
            "tdc": {},
            "galvo": {},
        }
        if self.devices.state == "ready":
            try:
                st = await self.devices.call("status", timeout_s=5)
                out.update(tdc=st["tdc"], galvo=st["galvo"])
            except Exception as exc:  # report, do not fail the listing
                out["worker"]["last_error"] = str(exc)
        return out

    async def start(self) -> None:
        if self.settings.devices_enabled:
            await self.devices.start()
        self.runs.start()
        await self.runner.start()
        log.info("fluxprobe %s serving data dir %s", self.version, self.settings.data_dir)

    async def stop(self) -> None:
        await self.runner.stop()
        await self.runs.stop()
        await self.devices.stop()
        self.db.close()
        log.info("fluxprobe daemon stopped cleanly")


def build_app(settings: Settings) -> FastAPI:
    """The daemon's ASGI app for ``settings`` (nothing starts until the lifespan runs)."""
    from .routes import ROUTERS

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        state = AppState(settings)
        app.state.fp = state
        await state.start()
        try:
            yield
        finally:
            await state.stop()

    app = FastAPI(
        title="fluxprobe",
        version=__version__,
        lifespan=lifespan,
        description="Passive single-photon flux probing: devices, datasets, jobs.",
        docs_url=None,
        redoc_url=None,
    )
    install_handlers(app)
    app.add_middleware(
        BodyLimit,
        max_bytes=settings.max_request_bytes,
        own_limit=[("POST", f"{API_PREFIX}/datasets")],  # max_upload_bytes (server.uploads)
        body_timeout_s=settings.body_timeout_s,
    )
    for r in ROUTERS:
        app.include_router(r, prefix=API_PREFIX)
    install_openapi(app, ROUTERS)  # every error answer declared, the WebSocket messages listed
    _mount_ui(app)
    return app
