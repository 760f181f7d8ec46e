"""fluxprobe daemon: FastAPI app factory, job queue on Dask, auth, scans, WebSocket feeds.

::

    from fluxprobe.server import build_app, load_settings, serve
    serve(load_settings("lab.yaml", data_dir="/data/lab"))

Start it with ``fluxprobe serve``; see ``docs/server.md``.
"""

import logging

import uvicorn

from .app import API_PREFIX, build_app
from .limits import uvicorn_config
from .settings import Settings, load_settings

__all__ = ["build_app", "load_settings", "Settings", "API_PREFIX", "serve"]


def serve(settings: Settings) -> None:
    """Run the daemon in the foreground (uvicorn; SIGTERM/Ctrl-C stop it cleanly).

    Uvicorn runs with the limits of :func:`server.limits.uvicorn_config`: request headers
    within ``header_timeout_s``, idle keep-alive connections closed after
    ``keep_alive_timeout_s``, requests cut ``shutdown_timeout_s`` after SIGTERM.
    """
    # deferred: heavy (Dask distributed)
    import distributed  # noqa: F401  (its import configures its loggers; ours wins below)

    logging.basicConfig(
        level=settings.log_level.upper(),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        force=True,
    )
    logging.getLogger("distributed").setLevel(logging.WARNING)

    uvicorn.Server(uvicorn_config(build_app(settings), settings)).run()
