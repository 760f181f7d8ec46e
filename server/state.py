"""The daemon's state: everything the routes reach (``app.state.fp``), built from the
settings; :func:`fluxprobe.server.app.build_app`'s lifespan starts and stops it."""

from __future__ import annotations

import logging
from typing import Any

from fluxprobe import __version__

from .auth import Lease, Tickets, TokenStore
from .datasets import Datasets
from .db import Database
from .devices import DeviceManager
from .disk import disk_public
from .jobs import JobQueue, JobRunner
from .runs import RunManager
from .settings import Settings
from .ws import Hub

__all__ = ["AppState"]

log = logging.getLogger("fluxprobe.server.app")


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
