"""Acquisitions and scans: the hardware queue, driven through the device worker.

A run (``kind`` acquisition or scan) is a row in ``runs``; runs use the devices one at a
time in the order they were created.  The worker streams photons into a dataset store and
reports progress as events; this module keeps the rows and the WebSocket feeds current.

States: ``queued → running ⇄ paused → complete | failed | aborted``; ``interrupted`` is a
scan stopped by a daemon shutdown.  On start-up every scan that was ``running``,
``paused``-by-restart or ``interrupted`` is queued again and *resumes from its last
completed pixel* (``ScanWriter.resume``); an acquisition that was running when the daemon
died is marked failed (its store keeps every photon up to the last flush).  A scan that
failed (e.g. the device worker crashed) can be resumed the same way.

A full disk (issue 14, finding 3) never wedges the queue: a final state that cannot be
written to the database is kept in memory (the API shows it), logged, and written again by
the hardware loop, which starts no run until every such state is written; while the disk
under ``data_dir`` is full (``disk_full_bytes``) queued runs wait, and start when space
returns.
"""

from __future__ import annotations

import asyncio
import builtins
import json
import logging
import math
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from fluxprobe.drivers.galvo import GalvoLimits
from fluxprobe.errors import Conflict, InputError, NotFound, SceneError
from fluxprobe.lab import ScanRequest
from fluxprobe.lab.checks import check_acquisition_request, check_scan_request
from fluxprobe.storage import open_acquisition, open_scan, scan_order

from .auth import User
from .datasets import Datasets
from .db import Database, loads, new_id, utc_now
from .devices import DeviceManager
from .settings import lab_config

if TYPE_CHECKING:
    from .ws import Hub

__all__ = ["RunManager"]

log = logging.getLogger(__name__)

ACTIVE = ("running", "paused")
PREVIEW_MAX = 64  # per-pixel counts preview on the WebSocket: at most 64 x 64


class _Preview:
    """A running scan's count preview: at most ``PREVIEW_MAX``² bins, O(1) per pixel.

    The bin of every pixel (from :func:`fluxprobe.storage.scan_order`) is computed once,
    when the scan is dispatched; each batch of pixels from the worker is added with one
    ``np.add.at``, never by looping over the pixels done so far.
    """

    def __init__(self, nx: int, ny: int, pattern: str) -> None:
        fx, fy = max(1, math.ceil(nx / PREVIEW_MAX)), max(1, math.ceil(ny / PREVIEW_MAX))
        self.px, self.py = math.ceil(nx / fx), math.ceil(ny / fy)
        ix, iy = scan_order(nx, ny, pattern)
        self.bin = ((iy // fy) * self.px + ix // fx).astype(np.int32)
        self.grid = np.zeros(self.px * self.py, dtype=np.int64)

    def add(self, indices: list[int], counts: list[int]) -> None:
        np.add.at(self.grid, self.bin[np.asarray(indices, dtype=np.int64)], counts)

    def public(self) -> dict:
        return {
            "nx": self.px,
            "ny": self.py,
            "counts": self.grid.reshape(self.py, self.px).tolist(),
        }


class RunManager:
    def __init__(
        self,
        db: Database,
        datasets: Datasets,
        devices: DeviceManager,
        hub: Hub,
        disk: Callable[[], dict] | None = None,
    ) -> None:
        self.db = db
        self.datasets = datasets
        self.devices = devices
        self.hub = hub
        self.disk = disk or (lambda: {"state": "ok"})
        #: run id -> a final state the database refused (sql, params, the row's new values)
        self._unsaved: dict[str, tuple[str, tuple, dict]] = {}
        self._waiting_for_space = False
        self.current: str | None = None
        self.live: dict[str, dict] = {}
        self._wake = asyncio.Event()
        self._done: dict[str, asyncio.Event] = {}
        self._task: asyncio.Task | None = None
        self._stopping = False

    # --- lifecycle -----------------------------------------------------------------------
    def recover(self) -> None:
        """After a restart: queue interrupted scans again, fail running acquisitions."""
        for r in self.db.all(
            "SELECT id, kind, state FROM runs WHERE state IN ('running', 'paused', 'interrupted')"
        ):
            if r["kind"] == "scan":
                sql = "UPDATE runs SET state = 'queued' WHERE id = ?"
                self._write(r["id"], sql, (r["id"],), {"state": "queued"})
                log.info("scan %s will resume from its last completed pixel", r["id"])
            else:
                err = (
                    "interrupted by a daemon restart; the store "
                    "keeps every photon up to its last flush"
                )
                now = utc_now()
                self._write(
                    r["id"],
                    "UPDATE runs SET state = 'failed', error = ?, finished_utc = ? WHERE id = ?",
                    (err, now, r["id"]),
                    {"state": "failed", "error": err, "finished_utc": now},
                )

    def start(self) -> None:
        self.recover()
        self._task = asyncio.create_task(self._loop(), name="runs")

    async def stop(self) -> None:
        self._stopping = True
        cur = self.current
        if cur is not None:
            try:
                await self.devices.call("control", run_id=cur, action="interrupt", timeout_s=5)
                ev = self._done.get(cur)
                if ev is not None:
                    await asyncio.wait_for(ev.wait(), 12)
            except Exception as exc:
                log.warning("interrupting %s: %s", cur, exc)
        if self._task is not None:
            self._task.cancel()
            try:
                await self._task
            except (asyncio.CancelledError, Exception):
                pass

    # --- requests ----------------------------------------------------------------------
    def _check_filter(self, name: str | None) -> None:
        """Refuse a colour filter the simulated lab's scene cannot render (as the lab would
        when the scan starts; one line, 422)."""
        if name in (None, "none"):
            return
        from fluxprobe.probing.simulate.lab import lab_scene  # deferred: heavy (pulls scipy)

        cfg = lab_config(self.devices.settings)
        if cfg.simulated_tdc:
            try:
                lab_scene(cfg.scene).set_filter(name)
            except SceneError as exc:
                raise InputError(str(exc)) from None

    def _check(self, kind: str, params: dict) -> None:
        """Refuse at submission what the run would refuse (``fluxprobe.lab.checks``, with
        the galvo limits and scene ranges the device worker reported at start-up; before
        it is ready, those two are checked when the run starts)."""
        info = self.devices.info or {}
        galvo, tdc = info.get("galvo"), info.get("tdc") or {}
        limits = GalvoLimits(*galvo["limits_deg"]) if galvo and "limits_deg" in galvo else None
        has_galvo = bool(galvo) or not info  # not known yet: the run will tell
        if kind == "acquisition":
            check_acquisition_request(
                params["exposure_s"],
                params.get("channels"),
                params.get("position_deg"),
                limits,
                has_galvo=has_galvo,
            )
            return
        ranges = (tdc.get("x_range_deg"), tdc.get("y_range_deg")) if info else None
        check_scan_request(
            ScanRequest.from_params(params),
            has_galvo=has_galvo,
            limits=limits,
            default_ranges=ranges,
            max_pixels=10**6,
        )

    def create(self, kind: str, user: User, params: dict) -> dict:
        self._check(kind, params)
        if kind == "scan":
            self._check_filter(params.get("filter"))
        row: dict[str, Any] = {
            "id": new_id("acq" if kind == "acquisition" else "scan"),
            "kind": kind,
            "state": "queued",
            "owner": user.name,
            "owner_id": user.id,
            "params_json": json.dumps(params),
            "seq": self.db.next_seq("runs"),
            "created_utc": utc_now(),
        }
        self.db.execute(
            "INSERT INTO runs(id, kind, state, owner, owner_id, params_json, seq, "
            "created_utc) VALUES (:id, :kind, :state, :owner, :owner_id, "
            ":params_json, :seq, :created_utc)",
            row,
        )
        self._wake.set()
        return self.public(self.row(row["id"], kind))

    def row(self, run_id: str, kind: str | None = None) -> dict:
        """A run's row, with its final state if that still waits to be written."""
        r = self.db.one("SELECT * FROM runs WHERE id = ?", (run_id,))
        if r is None or (kind is not None and r["kind"] != kind):
            raise NotFound(f"no {kind or 'run'} {run_id!r}")
        return self._overlay(r)

    def _overlay(self, r: dict) -> dict:
        u = self._unsaved.get(r["id"])
        return {**r, **u[2]} if u is not None else r

    def list(self, kind: str) -> list[dict]:
        return [
            self.public(self._overlay(r))
            for r in self.db.all("SELECT * FROM runs WHERE kind = ? ORDER BY seq", (kind,))
        ]

    def unsaved_public(self) -> builtins.list[str]:  # (list: the method above)
        """Ids of runs whose final state the database has not taken yet (for /health)."""
        return sorted(self._unsaved)

    def busy_datasets(self) -> set[str]:
        rows = self.db.all(
            "SELECT dataset_id FROM runs WHERE state IN "
            "('queued', 'running', 'paused') AND dataset_id IS NOT NULL"
        )
        return {r["dataset_id"] for r in rows}

    def public(self, r: dict, *, counts: bool = False) -> dict:
        """A run's public row; a scan's per-pixel ``counts`` only when asked (O(pixels))."""
        p = loads(r["params_json"])
        out = {
            k: r[k]
            for k in (
                "id",
                "state",
                "owner",
                "dataset_id",
                "error",
                "created_utc",
                "started_utc",
                "finished_utc",
            )
        }
        live = self.live.get(r["id"], {})
        if r["kind"] == "acquisition":
            out["exposure_s"] = p["exposure_s"]
            n = live.get("n_records")
            if n is None and r["dataset_id"]:
                n = self._store_records(r["dataset_id"])
            out["n_records"] = int(n or 0)
            return out
        n_pix = p["nx"] * p["ny"]
        done, photons, per_pixel = (
            self._store_counts(r["dataset_id"], counts) if r["dataset_id"] else (0, 0, [])
        )
        out.update(
            nx=p["nx"],
            ny=p["ny"],
            n_pixels=n_pix,
            dwell_time_s=p["dwell_time_s"],
            pattern=p.get("pattern", "raster"),
            pixels_done=done,
            n_records=photons,
            counts=per_pixel if counts else None,
            progress=done / n_pix,
            current_pixel=done if r["state"] == "running" and done < n_pix else None,
        )
        return out

    def _store_records(self, ds_id: str) -> int:
        try:
            return open_acquisition(self.datasets.row(ds_id)["path"]).n_records
        except Exception:
            return 0

    def _store_counts(self, ds_id: str, per_pixel: bool) -> tuple[int, int, builtins.list[int]]:
        """(pixels done, photons in them, their counts if ``per_pixel``) of a scan store."""
        try:
            s = open_scan(self.datasets.row(ds_id)["path"])
            c = np.asarray(s.counts[: s.pixels_done], dtype=np.int64)
            return int(c.size), int(c.sum()), c.tolist() if per_pixel else []
        except Exception:
            return 0, 0, []

    async def control(self, run_id: str, kind: str, action: str, user: User) -> dict:
        """stop (acquisitions), pause / resume / abort (scans)."""
        r = self.row(run_id, kind)
        state = r["state"]
        if action in ("stop", "abort"):
            if state == "queued" or (state in ("failed", "interrupted") and action == "abort"):
                self._set(run_id, "aborted", finished=True)
            elif state in ACTIVE:
                await self.devices.call("control", run_id=run_id, action=action)
            else:
                raise Conflict(f"{kind} {run_id} is {state}")
        elif action == "pause":
            if state != "running":
                raise Conflict(f"{kind} {run_id} is {state}, not running")
            await self.devices.call("control", run_id=run_id, action="pause")
        elif action == "resume":
            if state == "paused" and self.current == run_id:
                await self.devices.call("control", run_id=run_id, action="resume")
            elif state in ("failed", "interrupted", "paused") and kind == "scan":
                self.db.execute(
                    "UPDATE runs SET state = 'queued', error = NULL, "
                    "finished_utc = NULL WHERE id = ?",
                    (run_id,),
                )
                self._wake.set()
            else:
                raise Conflict(f"{kind} {run_id} is {state}; nothing to resume")
        return self.public(self.row(run_id))

    # --- the hardware loop ---------------------------------------------------------------
    def _set(
        self,
        run_id: str,
        state: str,
        *,
        error: str | None = None,
        finished: bool = False,
        started: bool = False,
    ) -> None:
        """Write a run's new state and publish it.

        A final state (``finished``) that the database refuses (a full disk, a lock held
        too long) is kept and retried by :meth:`_write_unsaved`; other writes raise.
        """
        sets = ["state = ?"]
        vals: list[object] = [state]
        values: dict = {"state": state}
        if error is not None or state in ("running", "complete"):
            sets.append("error = ?")
            vals.append(error)
            values["error"] = error
        if finished:
            sets.append("finished_utc = ?")
            vals.append(utc_now())
            values["finished_utc"] = vals[-1]
        if started:
            sets.append("started_utc = COALESCE(started_utc, ?)")
            vals.append(utc_now())
        sql = f"UPDATE runs SET {', '.join(sets)} WHERE id = ?"
        if finished:
            self._write(run_id, sql, (*vals, run_id), values)
        else:
            self.db.execute(sql, (*vals, run_id))
        r = self.row(run_id)
        self.hub.publish(
            "run",
            {"type": "run", "id": run_id, "kind": r["kind"], "state": state, "error": error},
            key=None,
        )

    def _write(self, run_id: str, sql: str, params: tuple, values: dict) -> None:
        """Execute a run's state change; keep it for a retry if the database refuses."""
        try:
            self.db.execute(sql, params)
        except Exception as exc:
            log.error(
                "run %s: its state %r cannot be written to the database (%s: %s); kept, "
                "and no run starts until it is written",
                run_id,
                values.get("state"),
                type(exc).__name__,
                exc,
            )
            self._unsaved[run_id] = (sql, params, values)
        else:
            self._unsaved.pop(run_id, None)

    def _write_unsaved(self) -> bool:
        """Write the final states the database refused before; True once none is left."""
        for run_id, (sql, params, values) in list(self._unsaved.items()):
            try:
                self.db.execute(sql, params)
            except Exception as exc:
                log.debug("run %s: state still not written: %s", run_id, exc)
                return False
            del self._unsaved[run_id]
            log.info("run %s: its state %r is written now", run_id, values.get("state"))
        return True

    def _may_start(self) -> bool:
        """Whether the loop may start a run: disk not full, states written, devices ready."""
        full = self.disk()["state"] == "full"
        if full != self._waiting_for_space:
            self._waiting_for_space = full
            if full:
                log.error("the data disk is full: no run starts until space returns")
            else:
                log.info("the data disk has space again: the queue moves on")
        if full or not self._write_unsaved():
            return False
        return self.devices.state == "ready"

    async def _loop(self) -> None:
        while not self._stopping:
            try:
                await asyncio.wait_for(self._wake.wait(), 1.0)
            except asyncio.TimeoutError:
                pass
            self._wake.clear()
            try:
                if not self._may_start():
                    continue
                r = self.db.one("SELECT * FROM runs WHERE state = 'queued' ORDER BY seq LIMIT 1")
            except Exception:  # e.g. the database unreadable: log, try again in a second
                log.exception("the hardware queue")
                continue
            if r is None:
                continue
            try:
                await self._execute(r)
            except asyncio.CancelledError:
                raise
            except Exception as exc:  # never let one run stop the hardware queue
                log.exception("run %s", r["id"])
                try:
                    line = (str(exc).strip().splitlines() or [""])[0]
                    self._set(
                        r["id"], "failed", error=f"{type(exc).__name__}: {line}", finished=True
                    )
                except Exception:
                    log.exception("run %s: recording its failure", r["id"])
            finally:
                self.current = None
            self._wake.set()

    async def _execute(self, r: dict) -> None:
        run_id, kind = r["id"], r["kind"]
        p = loads(r["params_json"])
        owner = User(r["owner_id"], r["owner"], "operator")
        resume = False
        if r["dataset_id"]:
            ds = self.datasets.row(r["dataset_id"])
            resume = kind == "scan" and Path(ds["path"]).exists()
            if not resume and Path(ds["path"]).exists():
                shutil.rmtree(ds["path"])
        else:
            ds = self.datasets.create(kind, owner, run_id)
            self.db.execute("UPDATE runs SET dataset_id = ? WHERE id = ?", (ds["id"], run_id))
        done = asyncio.Event()
        self._done[run_id] = done
        self.current = run_id
        self.live[run_id] = (
            {"preview": _Preview(p["nx"], p["ny"], p.get("pattern", "raster"))}
            if kind == "scan"
            else {}
        )
        self._set(run_id, "running", started=True)
        try:
            if kind == "acquisition":
                await self.devices.call(
                    "acquire",
                    run_id=run_id,
                    path=ds["path"],
                    exposure_s=p["exposure_s"],
                    channels=p.get("channels"),
                    position_deg=p.get("position_deg"),
                )
            else:
                await self.devices.call(
                    "scan", run_id=run_id, path=ds["path"], params=p, resume=resume
                )
        except Exception as exc:
            self._set(run_id, "failed", error=f"{type(exc).__name__}: {exc}", finished=True)
            return
        await done.wait()
        self._done.pop(run_id, None)
        self.live.pop(run_id, None)

    # --- events from the worker (on the event loop) ------------------------------------
    def on_event(self, ev: dict) -> None:
        """A worker event (on the event loop); an error is logged, never lost."""
        try:
            self._on_event(ev)
        except Exception:
            log.exception("device event %s of run %s", ev.get("type"), ev.get("run_id"))
            run_id = ev.get("run_id")
            final = ev.get("state") in ("complete", "failed", "aborted", "interrupted")
            if ev.get("type") == "run" and final and run_id in self._done:
                self._done[run_id].set()  # the queue must not wait for an event it lost

    def _on_event(self, ev: dict) -> None:
        t = ev.get("type")
        if t == "worker_crashed":
            self._worker_crashed(ev)
            return
        if t == "rate":
            self.hub.publish(
                "rate",
                {"type": "rate", "run_id": ev.get("run_id"), "channels_cps": ev["channels_cps"]},
                key="rate",
            )
            return
        run_id: str = ev.get("run_id", "")  # the run events all carry it
        live = self.live.get(run_id)
        if t == "progress" and live is not None:
            live["n_records"] = ev["n_records"]
            self.hub.publish(  # the worker's event type is "progress": ours goes last
                "acquisition", {**ev, "type": "acquisition_progress"}, key=f"acq:{run_id}"
            )
        elif t == "pixels" and live is not None:
            live["preview"].add(ev["indices"], ev["counts"])
            self.hub.publish("scan", self._scan_message(run_id, ev), key=f"scan:{run_id}")
        elif t == "run":
            state = ev["state"]
            final = state in ("complete", "failed", "aborted", "interrupted")
            if state == "interrupted" and not self._stopping:
                state = "failed"
            if not final and self.row(run_id)["state"] == state:
                return  # already published when the run was dispatched
            if state == "failed":
                log.error("run %s failed: %s", run_id, ev.get("error"))
            self._set(run_id, state, error=ev.get("error"), finished=final)
            if final and run_id in self._done:
                self._done[run_id].set()

    def _scan_message(self, run_id: str, ev: dict) -> dict:
        """Scan progress with a small per-pixel count preview (at most 64 x 64 bins)."""
        return {
            "type": "scan_progress",
            "id": run_id,
            "pixels_done": ev["pixels_done"],
            "n_pixels": ev["n_pixels"],
            "current_pixel": ev["indices"][-1] + 1,
            "preview": self.live[run_id]["preview"].public(),
        }

    def _worker_crashed(self, ev: dict) -> None:
        cur = self.current
        msg = f"device worker crashed (exit code {ev.get('exitcode')})"
        if cur is not None:
            r = self.row(cur)
            hint = (
                f"; POST /scans/{cur}/resume continues from the last completed pixel"
                if r["kind"] == "scan"
                else ""
            )
            self._set(cur, "failed", error=msg + hint, finished=True)
            if cur in self._done:
                self._done[cur].set()
        self.hub.publish(
            "devices", {"type": "devices", "state": "crashed", "detail": msg}, key=None
        )
        if ev.get("restart") and not self._stopping:
            asyncio.get_running_loop().create_task(self._restart())

    async def _restart(self) -> None:
        try:
            await self.devices.restart()
        except Exception as exc:
            log.error("device worker restart failed: %s", exc)
        self.hub.publish("devices", {"type": "devices", "state": self.devices.state}, key=None)
        self._wake.set()
