"""One router per resource; every route is thin and calls the domain modules."""

from . import (
    acquisitions,
    datasets,
    devices,
    estimates,
    health,
    jobs,
    results,
    scans,
    tcspc,
    tokens,
    ws,
)

ROUTERS = [
    health.router,
    tokens.router,
    devices.router,
    acquisitions.router,
    scans.router,
    datasets.router,
    tcspc.router,
    estimates.router,
    jobs.router,
    results.router,
    ws.router,
]
