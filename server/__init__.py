"""fluxprobe daemon: FastAPI app factory, job queue on Dask, auth, scans, WebSocket feeds.

::

    from fluxprobe.server import build_app, load_settings, serve
    serve(load_settings("lab.yaml", data_dir="/data/lab"))

Start it with ``fluxprobe serve``; see ``docs/server.md``.
"""

from .app import API_PREFIX, build_app
from .settings import Settings, load_settings

__all__ = ["build_app", "load_settings", "Settings", "API_PREFIX", "serve"]


def serve(settings: Settings) -> None:
    """Run the daemon in the foreground (uvicorn; SIGTERM/Ctrl-C stop it cleanly)."""
    import logging

    import distributed  # noqa: F401  (its import configures its loggers; ours wins below)
    import uvicorn

    logging.basicConfig(
        level=settings.log_level.upper(),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        force=True,
    )
    logging.getLogger("distributed").setLevel(logging.WARNING)
    uvicorn.run(
        build_app(settings),
        host=settings.host,
        port=settings.port,
        log_level=settings.log_level.lower(),
        access_log=False,
        log_config=None,
    )
