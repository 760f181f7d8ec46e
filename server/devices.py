"""The daemon's side of the device worker process (:mod:`server.device_worker`).

:class:`DeviceManager` spawns the worker, forwards calls with a timeout, turns the
worker's events into callbacks on the event loop, and notices when the worker dies: the
pipe closes, pending calls fail with :class:`~probing.errors.DeviceDisconnected`, the crash
(exit code, time) is kept for ``/health`` and ``/devices``, the ``on_event`` callback gets
``{"type": "worker_crashed", ...}`` and, if ``device_restart_after_crash`` is set, a fresh
worker is started.
"""

from __future__ import annotations

import asyncio
import itertools
import logging
import multiprocessing as mp
import os
import threading
from collections.abc import Callable
from concurrent.futures import Future
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess
from typing import Any

import fluxprobe.errors as perr
from fluxprobe import errors as cerr

from . import device_worker
from .db import utc_now
from .settings import Settings, lab_config

__all__ = ["DeviceManager", "lab_config", "rebuild_error"]

log = logging.getLogger(__name__)


def rebuild_error(err: tuple[str, str]) -> Exception:
    """The exception a worker reported as ``(class name, message)``."""
    name, msg = err
    cls = getattr(perr, name, None) or getattr(cerr, name, None)
    if isinstance(cls, type) and issubclass(cls, Exception):
        return cls(msg)
    return perr.DeviceError(f"{name}: {msg}")


class DeviceManager:
    def __init__(self, settings: Settings, on_event: Callable[[dict], None]) -> None:
        self.settings = settings
        self.on_event = on_event
        self.loop: asyncio.AbstractEventLoop | None = None
        self.state = "stopped"
        self.proc: BaseProcess | None = None
        self.conn: Connection | None = None
        self.info: dict = {}
        self.crashes = 0
        self.exitcode: int | None = None
        self.last_error: str | None = None
        self.last_crash_utc: str | None = None
        self._ids = itertools.count(1)
        self._pending: dict[int, Future] = {}
        self._lock = threading.Lock()
        self._ready: Future | None = None
        self._stopping = False

    # --- lifecycle -----------------------------------------------------------------------
    async def start(self) -> None:
        """Spawn the worker and wait until its devices are open (or it gave up)."""
        self.loop = asyncio.get_running_loop()
        self._stopping = False
        ctx = mp.get_context("spawn")
        parent, child = ctx.Pipe()
        s = self.settings
        try:
            lab = lab_config(s)
        except Exception as exc:  # an invalid lab config: say so in /health, keep the API
            self.last_error = f"{type(exc).__name__}: {exc}"
            log.error("devices unavailable: %s", self.last_error)
            return
        config = {
            "lab": lab,
            "flush_interval_s": s.flush_interval_s,
            "parent_pid": os.getpid(),
            "log_level": "WARNING",
        }
        self.proc = ctx.Process(
            target=device_worker.main, args=(child, config), name="fluxprobe-devices", daemon=True
        )
        self.state = "starting"
        self._ready = Future()
        self.proc.start()
        child.close()
        self.conn = parent
        threading.Thread(
            target=self._reader, args=(parent, self.proc), daemon=True, name="device-reader"
        ).start()
        try:
            info = await asyncio.wait_for(
                asyncio.wrap_future(self._ready), s.device_start_timeout_s
            )
        except asyncio.TimeoutError:
            self.last_error = f"device worker did not start in {s.device_start_timeout_s:g} s"
            log.error(self.last_error)
            self._kill()
            return
        except Exception as exc:
            self.last_error = f"{type(exc).__name__}: {exc}"
            log.error("devices unavailable: %s", self.last_error)
            return
        self.info = info
        self.state = "ready"
        log.info(
            "device worker pid %d ready: tdc %s, galvo %s",
            info["pid"],
            info["tdc"].get("kind"),
            info["galvo"].get("kind"),
        )

    async def stop(self) -> None:
        self._stopping = True
        if self.proc is None:
            return
        if self.state in ("ready", "busy"):
            try:
                await self.call("shutdown", timeout_s=15)
            except Exception as exc:
                log.warning("device worker shutdown: %s", exc)
        await asyncio.get_running_loop().run_in_executor(None, self.proc.join, 5)
        self._kill()
        self.state = "stopped"

    def _kill(self) -> None:
        if self.proc is not None and self.proc.is_alive():
            self.proc.kill()
            self.proc.join(2)

    # --- the reader thread ---------------------------------------------------------------
    def _reader(self, conn: Connection, proc: BaseProcess) -> None:
        while True:
            try:
                msg = conn.recv()
            except (EOFError, OSError):
                break
            kind = msg[0]
            if kind == "reply":
                _, req_id, ok, value = msg
                with self._lock:
                    fut = self._pending.pop(req_id, None)
                if fut is not None and not fut.done():
                    if ok:
                        fut.set_result(value)
                    else:
                        fut.set_exception(rebuild_error(value))
            elif kind == "event":
                self._emit(msg[1])
            elif kind == "ready" and self._ready is not None:  # set before the spawn
                self._ready.set_result(msg[1])
            elif kind == "fatal" and self._ready is not None:
                self._ready.set_exception(rebuild_error(msg[1]))
        proc.join(5)
        self._lost(proc)

    def _emit(self, payload: dict) -> None:
        if self.loop is not None and not self.loop.is_closed():
            self.loop.call_soon_threadsafe(self.on_event, payload)

    def _lost(self, proc: BaseProcess) -> None:
        code = proc.exitcode
        with self._lock:
            pending, self._pending = self._pending, {}
        if self._ready is not None and not self._ready.done():
            self._ready.set_exception(
                perr.DeviceError(f"device worker exited with code {code} while starting")
            )
        for fut in pending.values():
            if not fut.done():
                fut.set_exception(perr.DeviceDisconnected(f"device worker died (exit code {code})"))
        if self._stopping or proc is not self.proc:
            return
        was = self.state
        self.exitcode = code
        if was in ("ready", "busy"):
            self.crashes += 1
            self.last_crash_utc = utc_now()
            self.last_error = f"device worker crashed (exit code {code})"
            log.error("%s; the API and the queue keep running", self.last_error)
        self.state = "crashed"
        self._emit(
            {
                "type": "worker_crashed",
                "exitcode": code,
                "crashes": self.crashes,
                "restart": self.settings.device_restart_after_crash and was != "starting",
            }
        )

    async def restart(self) -> None:
        log.info("restarting the device worker")
        await self.start()

    # --- calls ---------------------------------------------------------------------------
    async def call(
        self, command: str, *, timeout_s: float | None = None, **kwargs: object
    ) -> dict[str, Any]:
        """Run a worker command; raises the worker's error, DeviceError when unavailable."""
        if self.state not in ("ready", "busy") or self.conn is None:
            detail = f": {self.last_error}" if self.last_error else ""
            raise perr.DeviceError(f"devices unavailable (worker {self.state}){detail}")
        req_id = next(self._ids)
        fut: Future = Future()
        with self._lock:
            self._pending[req_id] = fut
        try:
            self.conn.send(("call", req_id, command, kwargs))
        except (OSError, BrokenPipeError) as exc:
            with self._lock:
                self._pending.pop(req_id, None)
            raise perr.DeviceDisconnected(f"device worker unreachable: {exc}") from None
        timeout = timeout_s or self.settings.device_call_timeout_s
        try:
            return await asyncio.wait_for(asyncio.wrap_future(fut), timeout)
        except asyncio.TimeoutError:
            with self._lock:
                self._pending.pop(req_id, None)
            raise perr.DeviceTimeout(
                f"device worker did not answer {command!r} in {timeout:g} s"
            ) from None

    def public(self) -> dict:
        """The worker part of ``/health`` and ``/devices``."""
        alive = self.proc is not None and self.proc.is_alive()
        return {
            "state": self.state,
            "pid": self.proc.pid if alive and self.proc is not None else None,
            "exitcode": self.exitcode,
            "crashes": self.crashes,
            "last_error": self.last_error,
            "last_crash_utc": self.last_crash_utc,
        }
