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
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.responses import FileResponse, HTMLResponse
from fastapi.staticfiles import StaticFiles

import fluxprobe
from fluxprobe import __version__
from fluxprobe.contract import API_PREFIX
from fluxprobe.probing.simulate.lab import lab_scene

from .errors import install_handlers
from .limits import BodyLimit
from .openapi import install_openapi
from .routes import ROUTERS
from .settings import Settings, lab_config
from .state import AppState

__all__ = ["build_app", "AppState", "API_PREFIX"]

log = logging.getLogger(__name__)


def web_dir() -> Path:
    """The console's static files: ``fluxprobe/web`` when installed, ``web/`` in a checkout."""
    pkg = Path(fluxprobe.__file__).resolve().parent
    for d in (pkg / "web", pkg.parent / "web"):
        if (d / "index.html").is_file():
            return d
    raise RuntimeError(f"the web console's files are missing (looked in {pkg / 'web'})")


def _mount_ui(app: FastAPI) -> None:
    """``/`` (the console), ``/web/*`` (its assets), ``/docs`` and ``/redoc`` (offline)."""
    import fastapi_offline  # deferred: heavy (FastAPI)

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


def _lab_bounds(settings: Settings) -> tuple:
    """What the lab config says a run may ask for: the galvo's limits (degrees; None: a
    device reports them) and the colour filters a scan may use (None: any)."""
    cfg = lab_config(settings)
    filters = None
    if cfg.simulated_tdc and not lab_scene(cfg.scene).colour_scene:
        filters = ["none"]
    return getattr(cfg.galvo, "limits_deg", None), filters


def build_app(settings: Settings) -> FastAPI:
    """The daemon's ASGI app for ``settings`` (nothing starts until the lifespan runs)."""

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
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
    # every error answer declared, the WebSocket messages listed, the lab's bounds
    install_openapi(app, ROUTERS, *_lab_bounds(settings))
    _mount_ui(app)
    return app
