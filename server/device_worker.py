"""The device worker: a child process that owns the TDC and the galvos.

The daemon (:mod:`server.devices`) starts it with :func:`main` in a *spawned* process, so a
driver crash (a segfault in PHLib, a hung libusb call, ``kill -9``) takes down this process
only; the API and the job queue keep running and the daemon reports the crash.

Protocol over a :func:`multiprocessing.Pipe` (pickled tuples):

* daemon → worker: ``("call", req_id, command, kwargs)``;
* worker → daemon: ``("ready", info)`` or ``("fatal", error)`` once at start,
  ``("reply", req_id, ok, value_or_error)``, ``("event", payload)``.

Errors travel as ``(class name, one line)`` and are rebuilt from :mod:`probing.errors`.
Acquisitions and scans run in a thread of the worker and stream straight into their
stores (``storage.AcquisitionWriter`` / ``ScanWriter``), so the daemon never holds photon
data; their progress comes back as events.  The worker exits when the daemon goes away
(pipe closed or parent gone), leaving any store it was writing resumable.
"""

from __future__ import annotations

import logging
import os
import threading
import time
import traceback

log = logging.getLogger("fluxprobe.server.device_worker")

EVENT_INTERVAL_S = 0.1  # at most ~10 events/s of each kind


def _err(exc: BaseException) -> tuple[str, str]:
    text = str(exc).strip()
    return type(exc).__name__, (text.splitlines()[0] if text else type(exc).__name__)


def grid_positions(nx: int, ny: int, pattern: str, x_range, y_range):
    """Galvo (x, y) of every pixel in scan order, degrees: float64[nx·ny, 2]."""
    import numpy as np

    from fluxprobe.storage import scan_order

    ix, iy = scan_order(nx, ny, pattern)
    xs = np.linspace(x_range[0], x_range[1], nx) if nx > 1 else np.array([x_range[0]])
    ys = np.linspace(y_range[0], y_range[1], ny) if ny > 1 else np.array([y_range[0]])
    return np.stack([xs[ix], ys[iy]], axis=1)


class _Run:
    def __init__(self, run_id: str) -> None:
        self.id = run_id
        self.stop = threading.Event()  # stop an acquisition (keep data, complete store)
        self.abort = threading.Event()
        self.interrupt = threading.Event()  # daemon shutting down: leave resumable
        self.resume = threading.Event()
        self.resume.set()
        self.thread: threading.Thread | None = None

    def halted(self) -> str | None:
        if self.interrupt.is_set():
            return "interrupted"
        if self.abort.is_set():
            return "aborted"
        return None


class Worker:
    def __init__(self, conn, config: dict) -> None:
        self.conn = conn
        self.config = config
        self._send_lock = threading.Lock()
        self.run: _Run | None = None
        self.tdc = self.galvo = self.source = self.lab = None
        self.settings = None
        self.position = (0.0, 0.0)

    # --- plumbing ------------------------------------------------------------------
    def send(self, *msg) -> None:
        with self._send_lock:
            self.conn.send(msg)

    def event(self, payload: dict) -> None:
        try:
            self.send("event", payload)
        except (OSError, EOFError, BrokenPipeError):
            os._exit(3)

    def open_devices(self) -> dict:
        from fluxprobe.drivers import connect_galvo, connect_tdc

        cfg = self.config
        tdc_cfg = dict(cfg.get("tdc") or {})
        galvo_cfg = dict(cfg.get("galvo") or {})
        self.simulated_tdc = tdc_cfg.get("kind", "simulated") == "simulated"
        self.simulated_galvo = galvo_cfg.get("kind", "simulated") == "simulated"
        if self.simulated_tdc:
            from fluxprobe.drivers.sim_lab import LabPhotonSource
            from fluxprobe.probing.simulate.lab import lab_scene

            self.lab = lab_scene(tdc_cfg.pop("lab_scene", None) or cfg.get("lab_scene") or "fan")
            self.source = LabPhotonSource(self.lab)
            tdc_cfg.setdefault("paced", bool(cfg.get("sim_paced", True)))
        self.tdc = connect_tdc(tdc_cfg, source=self.source)
        self.settings = self.tdc.configure(cfg.get("tdc_settings") or None)
        listener = (
            self.source.set_position if self.source is not None and self.simulated_galvo else None
        )
        self.galvo = connect_galvo(galvo_cfg, listener=listener)
        # cached: status() must not talk to the controller while a scan thread does
        self.galvo_identity = self.galvo.identify()
        self.galvo_limits = self.galvo.limits()
        return self.status()

    def close_devices(self) -> None:
        for dev in (self.galvo, self.tdc):
            if dev is not None:
                try:
                    dev.close()
                except Exception:
                    pass

    # --- commands ----------------------------------------------------------------------
    def status(self) -> dict:
        tdc = {
            "kind": "simulated"
            if self.simulated_tdc
            else (self.config.get("tdc") or {}).get("kind"),
            "class": type(self.tdc).__name__,
            "resolution_s": self.tdc.resolution_s,
            "settings": self.settings.model_dump(mode="json"),
        }
        if self.lab is not None:
            tdc["lab_scene"] = self.lab.name
            tdc["dead_time_s"] = self.lab.detector.dead_time_s
            tdc["x_range_deg"] = list(self.lab.x_range_deg)
            tdc["y_range_deg"] = list(self.lab.y_range_deg)
        lim = self.galvo_limits
        galvo = {
            "kind": "simulated" if self.simulated_galvo else "serial",
            "identity": self.galvo_identity,
            "position_deg": list(self.position),
            "limits_deg": [lim.x_min_deg, lim.x_max_deg, lim.y_min_deg, lim.y_max_deg],
        }
        return {"tdc": tdc, "galvo": galvo, "busy_run_id": self._busy()}

    def _busy(self) -> str | None:
        r = self.run
        return r.id if r is not None and r.thread is not None and r.thread.is_alive() else None

    def _check_idle(self) -> None:
        from fluxprobe.errors import Conflict

        busy = self._busy()
        if busy:
            raise Conflict(f"the devices are busy with {busy}")

    def cmd_status(self) -> dict:
        return self.status()

    def cmd_configure(self, settings: dict) -> dict:
        self._check_idle()
        merged = {
            **self.settings.model_dump(),
            **{k: v for k, v in settings.items() if v is not None},
        }
        self.settings = self.tdc.configure(merged)
        return self.status()

    def cmd_move(self, x_deg: float, y_deg: float) -> dict:
        self._check_idle()
        self._move(x_deg, y_deg, 0.0)
        return self.status()

    def _move(self, x: float, y: float, settle_s: float) -> None:
        from fluxprobe.errors import DeviceError

        self.galvo.move_and_settle(x, y, timeout_s=2.0)
        self.position = (float(x), float(y))
        if settle_s > 0:
            time.sleep(settle_s)
        if self.source is not None and self.simulated_galvo:
            px, py = self.source.position
            if abs(px - x) > 6e-5 or abs(py - y) > 6e-5:
                raise DeviceError(f"simulated lab did not follow the galvo to ({x:g}, {y:g}) deg")

    def _metadata(self, extra: dict) -> dict:
        md = {
            "device": {k: v for k, v in self.status().items() if k != "busy_run_id"},
            "dead_time_s": self.lab.detector.dead_time_s if self.lab is not None else None,
            "scene": (
                {
                    "lab": self.lab.name,
                    "seed": self.lab.seed,
                    "start_phase": self.source.start_phase,
                }
                if self.lab is not None
                else None
            ),
        }
        md.update(extra)
        return md

    def _start(self, run_id: str, target, *args) -> dict:
        self._check_idle()
        run = _Run(run_id)
        self.run = run
        run.thread = threading.Thread(
            target=self._guard, args=(run, target, *args), name=f"run-{run_id}", daemon=True
        )
        run.thread.start()
        return {"accepted": True}

    def _guard(self, run: _Run, target, *args) -> None:
        try:
            target(run, *args)
        except BaseException as exc:  # report, never die silently
            log.debug("run %s failed:\n%s", run.id, traceback.format_exc())
            name, line = _err(exc)
            self.event(
                {"type": "run", "run_id": run.id, "state": "failed", "error": f"{name}: {line}"}
            )

    def cmd_acquire(
        self,
        run_id: str,
        path: str,
        exposure_s: float,
        channels: list[int] | None = None,
        position_deg: tuple[float, float] | None = None,
    ) -> dict:
        return self._start(run_id, self._acquire, path, exposure_s, channels, position_deg)

    def cmd_scan(self, run_id: str, path: str, params: dict, resume: bool) -> dict:
        return self._start(run_id, self._scan, path, params, resume)

    def cmd_control(self, run_id: str, action: str) -> dict:
        from fluxprobe.errors import Conflict

        run = self.run
        if run is None or run.id != run_id or self._busy() != run_id:
            raise Conflict(f"{run_id} is not running on the devices")
        if action == "stop":
            run.stop.set()
        elif action == "abort":
            run.abort.set()
            run.resume.set()
        elif action == "interrupt":
            run.interrupt.set()
            run.resume.set()
        elif action == "pause":
            run.resume.clear()
        elif action == "resume":
            run.resume.set()
        else:
            raise ValueError(f"unknown action {action!r}")
        return {"ok": True}

    # --- runs ----------------------------------------------------------------------------
    def _acquire(self, run: _Run, path: str, exposure_s: float, channels, position) -> None:
        import numpy as np

        from fluxprobe.errors import DeviceError
        from fluxprobe.probing.phase import exact_resolution
        from fluxprobe.storage import AcquisitionWriter

        if position is not None:
            self._move(*position, 0.0)
        elif self.source is not None and not self.simulated_galvo:
            self.source.set_position(0.0, 0.0)
        tdc, src = self.tdc, self.source
        q = tdc.resolution_s
        writer = AcquisitionWriter(
            path,
            q,
            metadata=self._metadata(
                {
                    "position_deg": list(position) if position is not None else list(self.position),
                    "requested_exposure_s": exposure_s,
                    "channels_kept": channels,
                }
            ),
            flush_interval_s=float(self.config.get("flush_interval_s", 0.5)),
        )
        self.event({"type": "run", "run_id": run.id, "state": "running"})
        ms = round(exposure_s * 1000)
        stop_tick = int(ms / (1000 * exact_resolution(q)))
        keep = np.asarray(channels, dtype=np.uint8) if channels else None
        photons, marker_from, lost_booked = 0, 0, 0
        last_ev, last_exp, per_ch = time.monotonic(), 0, {}
        state = "complete"
        try:
            tdc.start(exposure_s)
            while True:
                batch = tdc.read_events(timeout_s=0.5)
                ticks, chans = batch.ticks, batch.channels
                if keep is not None and ticks.size:
                    m = np.isin(chans, keep)
                    ticks, chans = ticks[m], chans[m]
                if ticks.size:
                    writer.append(ticks, chans)
                    photons += int(ticks.size)
                    for c, n in zip(*np.unique(chans, return_counts=True)):
                        per_ch[int(c)] = per_ch.get(int(c), 0) + int(n)
                if batch.marker_ticks.size:
                    writer.append_markers(batch.marker_ticks, batch.marker_bits)
                if src is not None:
                    upto = stop_tick if batch.finished else writer.exposure_ticks
                    mt, mb = src.markers(marker_from, upto)
                    if mt.size:
                        writer.append_markers(mt, mb)
                    marker_from = max(marker_from, upto)
                if batch.overflows:
                    writer.add_overflows(batch.overflows)
                if batch.records_lost:
                    writer.add_lost_records(batch.records_lost)
                    lost_booked += batch.records_lost
                    writer.record_event("fifo_overrun", {"records_lost": batch.records_lost})
                now = time.monotonic()
                if now - last_ev >= EVENT_INTERVAL_S or batch.finished:
                    exp = writer.exposure_ticks
                    dt = (exp - last_exp) * q
                    rates = {str(c): n / dt for c, n in per_ch.items()} if dt > 0 else {}
                    self.event({"type": "rate", "channels_cps": rates, "run_id": run.id})
                    self.event(
                        {
                            "type": "progress",
                            "run_id": run.id,
                            "n_records": photons,
                            "device_s": exp * q,
                            "exposure_s": exposure_s,
                        }
                    )
                    last_ev, last_exp, per_ch = now, exp, {}
                if batch.finished:
                    break
                halted = run.halted()
                if run.stop.is_set() or halted:
                    state = halted or "aborted"
                    break
            stats = tdc.stop()
        except DeviceError as exc:
            writer.record_event("device_error", str(exc))
            writer.close(complete=False)
            name, line = _err(exc)
            self.event(
                {
                    "type": "run",
                    "run_id": run.id,
                    "state": "failed",
                    "n_records": photons,
                    "error": f"{name}: {line} (kept {photons} photons, store incomplete)",
                }
            )
            return
        except BaseException:
            writer.record_event("aborted", "worker error")
            writer.close(complete=False)
            raise
        if state == "complete":
            writer.set_exposure(max(stop_tick, writer.exposure_ticks))
            complete = stats.complete
            if not complete:
                writer.record_event("incomplete", {"records_lost": stats.records_lost})
            writer.close(complete=complete)
            err = None if complete else f"{stats.records_lost} records lost (FIFO overrun)"
            self.event(
                {
                    "type": "run",
                    "run_id": run.id,
                    "state": "complete" if complete else "failed",
                    "n_records": photons,
                    "error": err,
                }
            )
        else:
            writer.record_event("stopped", {"reason": state})
            writer.close(complete=state == "aborted")  # a stopped run is a shorter, whole one
            self.event(
                {
                    "type": "run",
                    "run_id": run.id,
                    "state": "aborted" if state == "aborted" else "interrupted",
                    "n_records": photons,
                }
            )

    def _scan(self, run: _Run, path: str, p: dict, resume: bool) -> None:
        from fluxprobe.errors import DeviceError, InputError
        from fluxprobe.storage import ScanWriter

        x_range = p.get("x_range_deg") or (self.lab.x_range_deg if self.lab else None)
        y_range = p.get("y_range_deg") or (self.lab.y_range_deg if self.lab else None)
        if x_range is None or y_range is None:
            raise InputError("give x_range and y_range for a real scanner")
        limits = self.galvo_limits
        for x, y in ((x_range[0], y_range[0]), (x_range[1], y_range[1])):
            limits.check(x, y)
        nx, ny, dwell = int(p["nx"]), int(p["ny"]), float(p["dwell_time_s"])
        if resume:
            writer = None
            deadline = time.monotonic() + 10  # an orphaned writer may still hold the lock
            while writer is None:
                try:
                    writer = ScanWriter.resume(path)
                except Exception:
                    if time.monotonic() > deadline:
                        raise
                    time.sleep(0.2)
        else:
            writer = ScanWriter(
                path,
                nx,
                ny,
                self.tdc.resolution_s,
                dwell,
                pattern=p.get("pattern", "raster"),
                x_range=x_range,
                y_range=y_range,
                metadata=self._metadata(
                    {"settle_s": p.get("settle_time_s", 0.0), "position_units": "deg"}
                ),
            )
        pos = grid_positions(nx, ny, p.get("pattern", "raster"), x_range, y_range)
        n = nx * ny
        start = writer.pixels_done
        self.event({"type": "run", "run_id": run.id, "state": "running", "pixels_done": start})
        lost = 0
        i = start
        try:
            for i in range(start, n):
                if not run.resume.is_set():
                    self.event(
                        {"type": "run", "run_id": run.id, "state": "paused", "pixels_done": i}
                    )
                    run.resume.wait()
                    if not run.halted():
                        self.event(
                            {"type": "run", "run_id": run.id, "state": "running", "pixels_done": i}
                        )
                halted = run.halted()
                if halted:
                    writer.record_event(halted, {"pixel": i})
                    writer.close(complete=False)
                    self.event({"type": "run", "run_id": run.id, "state": halted, "pixels_done": i})
                    return
                x, y = float(pos[i, 0]), float(pos[i, 1])
                self._move(x, y, float(p.get("settle_time_s", 0.0)))
                events, stats = self.tdc.acquire(dwell)
                ticks = events.ticks[events.channels == 1] if self.simulated_tdc else events.ticks
                if not stats.complete:
                    lost += stats.records_lost
                    writer.record_event(
                        "fifo_overrun", {"pixel": i, "records_lost": stats.records_lost}
                    )
                writer.write_pixel(i, ticks, position=(x, y))
                self.event(
                    {
                        "type": "pixel",
                        "run_id": run.id,
                        "index": i,
                        "count": int(ticks.size),
                        "pixels_done": i + 1,
                        "n_pixels": n,
                    }
                )
                self.event(
                    {"type": "rate", "run_id": run.id, "channels_cps": {"1": ticks.size / dwell}}
                )
        except DeviceError as exc:
            writer.record_event("device_error", {"pixel": i, "detail": str(exc)})
            done = writer.pixels_done
            writer.close(complete=False)
            name, line = _err(exc)
            self.event(
                {
                    "type": "run",
                    "run_id": run.id,
                    "state": "failed",
                    "pixels_done": done,
                    "error": f"{name} at pixel {i}: {line} (resume continues from there)",
                }
            )
            return
        except BaseException:
            writer.record_event("aborted", {"pixel": i})
            writer.close(complete=False)
            raise
        writer.close(complete=lost == 0)
        self.event(
            {
                "type": "run",
                "run_id": run.id,
                "state": "complete" if lost == 0 else "failed",
                "pixels_done": n,
                "error": None if lost == 0 else f"{lost} records lost (FIFO overrun)",
            }
        )

    # --- main loop ---------------------------------------------------------------------
    def serve(self) -> None:
        while True:
            try:
                msg = self.conn.recv()
            except (EOFError, OSError):
                os._exit(0)  # the daemon went away: stores stay resumable
            _, req_id, command, kwargs = msg
            if command == "shutdown":
                run = self.run
                if run is not None:
                    run.interrupt.set()
                    run.resume.set()
                    if run.thread is not None:
                        run.thread.join(timeout=10)
                self.close_devices()
                self.send("reply", req_id, True, None)
                return
            try:
                value = getattr(self, f"cmd_{command}")(**kwargs)
                self.send("reply", req_id, True, value)
            except Exception as exc:
                self.send("reply", req_id, False, _err(exc))


def _watch_parent(ppid: int) -> None:
    while True:
        time.sleep(0.25)
        if os.getppid() != ppid:
            os._exit(0)


def main(conn, config: dict) -> None:
    """Entry point of the spawned worker process."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the daemon decides when we stop
    logging.basicConfig(level=config.get("log_level", "WARNING"))
    threading.Thread(target=_watch_parent, args=(config["parent_pid"],), daemon=True).start()
    worker = Worker(conn, config)
    try:
        info = worker.open_devices()
    except Exception as exc:
        worker.close_devices()
        worker.send("fatal", _err(exc))
        return
    worker.send("ready", {**info, "pid": os.getpid()})
    worker.serve()
