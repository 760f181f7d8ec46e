"""One router per resource; every route is thin and calls the domain modules."""

from . import acquisitions, datasets, devices, health, jobs, scans, tokens, ws

ROUTERS = [
    health.router,
    tokens.router,
    devices.router,
    acquisitions.router,
    scans.router,
    datasets.router,
    jobs.router,
    ws.router,
]
