"""fluxprobe daemon: FastAPI app factory, job queue on Dask, auth, scans, WebSocket feeds.

::

    from fluxprobe.server import build_app, load_settings, serve
    serve(load_settings("lab.yaml", data_dir="/data/lab"))

Start it with ``fluxprobe serve``; see ``docs/server.md``.

The names are imported lazily, like the root package's: a module of the daemon imported on
its own (the device worker process imports :mod:`server.device_worker`, ``fluxprobe token``
imports :mod:`server.auth`) does not load the web app, FastAPI and Dask.
"""

from __future__ import annotations

import logging
import os
from typing import TYPE_CHECKING

from fluxprobe import lazy_getattr

if TYPE_CHECKING:
    from .settings import Settings

_EXPORTS = {
    "build_app": "fluxprobe.server.app",
    "API_PREFIX": "fluxprobe.server.app",
    "load_settings": "fluxprobe.server.settings",
    "Settings": "fluxprobe.server.settings",
}

__all__ = ["build_app", "load_settings", "Settings", "API_PREFIX", "serve"]


__getattr__ = lazy_getattr(__name__, _EXPORTS)


def __dir__() -> list[str]:
    return __all__


def serve(settings: Settings) -> None:
    """Run the daemon in the foreground (uvicorn; SIGTERM/Ctrl-C stop it cleanly).

    Uvicorn runs with the limits of :func:`server.limits.uvicorn_config`: request headers
    within ``header_timeout_s``, idle keep-alive connections closed after
    ``keep_alive_timeout_s``, requests cut ``shutdown_timeout_s`` after SIGTERM.
    """
    import uvicorn  # deferred: heavy (uvicorn), the daemon only

    from .app import build_app  # deferred: heavy (FastAPI), the daemon only
    from .limits import uvicorn_config  # deferred: heavy (uvicorn), the daemon only

    logging.basicConfig(
        level=settings.log_level.upper(),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        force=True,
    )
    # Dask is imported with the first job (server.jobs); its import sets its loggers'
    # levels from its config, which says warning here unless the environment says otherwise
    os.environ.setdefault("DASK_LOGGING__DISTRIBUTED", "warning")
    logging.getLogger("distributed").setLevel(logging.WARNING)  # if imported already

    uvicorn.Server(uvicorn_config(build_app(settings), settings)).run()
