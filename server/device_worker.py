"""The device worker: a child process that owns the TDC and the galvos.

The daemon (:mod:`server.devices`) starts it with :func:`main` in a *spawned* process, so a
driver crash (a segfault in PHLib, a hung libusb call, ``kill -9``) takes down this process
only; the API and the job queue keep running and the daemon reports the crash.

Protocol over a :func:`multiprocessing.Pipe` (pickled tuples):

* daemon → worker: ``("call", req_id, command, kwargs)``;
* worker → daemon: ``("ready", info)`` or ``("fatal", error)`` once at start,
  ``("reply", req_id, ok, value_or_error)``, ``("event", payload)``.

Errors travel as ``(class name, one line)`` and are rebuilt from :mod:`fluxprobe.errors`.
The devices are a :class:`fluxprobe.lab.Lab` opened from the daemon's lab config, and
acquisitions and scans are :func:`fluxprobe.lab.run_acquisition` and
:func:`fluxprobe.lab.run_scan` (the CLI's runs) in a thread of the worker, streaming
straight into their stores, so the daemon never holds photon data; their progress comes
back as events.  The worker exits when the daemon goes away
(pipe closed or parent gone), leaving any store it was writing resumable.
"""

from __future__ import annotations

import logging
import os
import signal
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, cast

from fluxprobe.errors import Conflict, DeviceError

if TYPE_CHECKING:
    from multiprocessing.connection import Connection

    from fluxprobe.lab import AcquisitionProgress, Lab, PixelProgress

    #: a run's body: (run, its arguments...) -> its final ``run`` event
    _RunTarget = Callable[..., dict[str, Any]]

log = logging.getLogger("fluxprobe.server.device_worker")

EVENT_INTERVAL_S = 0.1  # at most ~10 events/s of each kind (progress, pixels, rate)


def _err(exc: BaseException) -> tuple[str, str]:
    text = str(exc).strip()
    return type(exc).__name__, (text.splitlines()[0] if text else type(exc).__name__)


class _Run:
    def __init__(self, run_id: str) -> None:
        from fluxprobe.lab import RunControl  # deferred: see _self_check (fatal, not a crash)

        self.id = run_id
        self.control = RunControl()
        self.thread: threading.Thread | None = None
        self.finished = threading.Event()  # set before the run's final event is sent


class _PixelBatch:
    """A scan's pixels, sent as one ``pixels`` event (and one ``rate``) at most every
    :data:`EVENT_INTERVAL_S`, so the daemon's event loop sees ~10 events/s whatever the
    dwell time (issue 14, finding 2: one event per pixel at 1 ms froze the API)."""

    def __init__(self, run_id: str, send: Callable[[dict[str, Any]], None]) -> None:
        self.run_id, self.send = run_id, send
        self.indices: list[int] = []
        self.counts: list[int] = []
        self.last: PixelProgress | None = None
        self.t_sent = time.monotonic()

    def add(self, px: PixelProgress) -> None:
        self.indices.append(px.index)
        self.counts.append(px.count)
        self.last = px
        if time.monotonic() - self.t_sent >= EVENT_INTERVAL_S:
            self.flush()

    def flush(self) -> None:
        self.t_sent = time.monotonic()
        px = self.last
        if px is None or not self.indices:
            return
        ev = {
            "type": "pixels",
            "run_id": self.run_id,
            "indices": self.indices,
            "counts": self.counts,
            "pixels_done": px.pixels_done,
            "n_pixels": px.n_pixels,
        }
        self.indices, self.counts = [], []
        self.send(ev)
        self.send(
            {"type": "rate", "run_id": self.run_id, "channels_cps": {"1": px.count / px.dwell_s}}
        )


class Worker:
    def __init__(self, conn: Connection, config: dict[str, Any]) -> None:
        self.conn = conn
        self.config = config
        self._send_lock = threading.Lock()
        self.run: _Run | None = None
        self.lab: Lab | None = None

    # --- plumbing ------------------------------------------------------------------
    def send(self, *msg: object) -> None:
        with self._send_lock:
            self.conn.send(msg)

    def event(self, payload: dict) -> None:
        try:
            self.send("event", payload)
        except (OSError, EOFError, BrokenPipeError):
            os._exit(3)

    def open_devices(self) -> dict:
        from fluxprobe.lab import Lab  # deferred: see _self_check (fatal, not a crash)

        self.lab = Lab(self.config["lab"])
        return self.status()

    def close_devices(self) -> None:
        if self.lab is not None:
            self.lab.close()

    # --- commands ----------------------------------------------------------------------
    def _open_lab(self) -> Lab:
        """The open devices (DeviceError before :meth:`open_devices` or after closing)."""
        if self.lab is None:
            raise DeviceError("the devices are not open")
        return self.lab

    def status(self) -> dict:
        return {**self._open_lab().status(), "busy_run_id": self._busy()}

    def _busy(self) -> str | None:
        """The run on the devices: started and its final event not yet sent.

        Not the thread's liveness: the thread still runs for a moment after the final
        event, and the daemon dispatches the next queued run as soon as that event
        arrives (issue 14, finding 5).
        """
        r = self.run
        return r.id if r is not None and not r.finished.is_set() else None

    def _check_idle(self) -> None:
        busy = self._busy()
        if busy:
            raise Conflict(f"the devices are busy with {busy}")

    def cmd_status(self) -> dict:
        return self.status()

    def cmd_configure(self, settings: dict) -> dict:
        self._check_idle()
        self._open_lab().configure(settings)
        return self.status()

    def cmd_move(self, x_deg: float, y_deg: float) -> dict:
        self._check_idle()
        self._open_lab().move(x_deg, y_deg)
        return self.status()

    def _start(self, run_id: str, target: _RunTarget, *args: object) -> dict:
        self._check_idle()
        run = _Run(run_id)
        self.run = run
        run.thread = threading.Thread(
            target=self._guard, args=(run, target, *args), name=f"run-{run_id}", daemon=True
        )
        run.thread.start()
        return {"accepted": True}

    def _guard(self, run: _Run, target: _RunTarget, *args: object) -> None:
        """Run ``target`` (which returns its final ``run`` event) and send that event,
        after marking the run finished: once the daemon sees it, the devices are free."""
        try:
            final = target(run, *args)
        except BaseException as exc:  # report, never die silently
            # the traceback goes to the daemon's log (the worker's stderr is the daemon's)
            log.error("run %s failed:\n%s", run.id, traceback.format_exc())
            name, line = _err(exc)
            final = {"type": "run", "run_id": run.id, "state": "failed", "error": f"{name}: {line}"}
        else:
            if final.get("state") == "failed":
                log.error("run %s failed: %s", run.id, final.get("error"))
        run.finished.set()
        self.event(final)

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
        run = self.run
        if run is None or run.id != run_id or self._busy() != run_id:
            raise Conflict(f"{run_id} is not running on the devices")
        if action not in ("stop", "abort", "interrupt", "pause", "resume"):
            raise ValueError(f"unknown action {action!r}")
        getattr(run.control, action)()
        return {"ok": True}

    # --- runs: fluxprobe.lab's, the ones the CLI runs ----------------------------------
    def _acquire(
        self,
        run: _Run,
        path: str,
        exposure_s: float,
        channels: list[int] | None,
        position: Sequence[float] | None,  # a pair (the API checked it), a list off JSON
    ) -> dict:
        # deferred: see _self_check (fatal, not a crash)
        from fluxprobe.lab import AcquisitionRequest, StoreOptions, run_acquisition

        self.event({"type": "run", "run_id": run.id, "state": "running"})

        def progress(p: AcquisitionProgress) -> None:
            dt = p.interval_s
            rates = {str(c): n / dt for c, n in p.channel_counts.items()} if dt > 0 else {}
            self.event({"type": "rate", "channels_cps": rates, "run_id": run.id})
            self.event(
                {
                    "type": "progress",
                    "run_id": run.id,
                    "n_records": p.photons,
                    "device_s": p.device_s,
                    "exposure_s": p.exposure_s,
                }
            )

        request = AcquisitionRequest(
            exposure_s,
            channels=channels,
            position=cast("tuple[float, float]", tuple(position)) if position is not None else None,
        )
        res = run_acquisition(
            self._open_lab(),
            path,
            request,
            StoreOptions(flush_interval_s=float(self.config.get("flush_interval_s", 0.5))),
            control=run.control,
            on_progress=progress,
            progress_interval_s=EVENT_INTERVAL_S,
        )
        state = {"complete": "complete", "stopped": "aborted", "interrupted": "interrupted"}.get(
            res.state, "failed"
        )
        return {
            "type": "run",
            "run_id": run.id,
            "state": state,
            "n_records": res.photons,
            "error": None if state != "failed" else res.error,
        }

    def _scan(self, run: _Run, path: str, p: dict, resume: bool) -> dict:
        # deferred: see _self_check (fatal, not a crash)
        from fluxprobe.lab import ScanRequest, StoreOptions, run_scan

        batch = _PixelBatch(run.id, self.event)

        def on_state(state: str, done: int) -> None:
            batch.flush()
            self.event({"type": "run", "run_id": run.id, "state": state, "pixels_done": done})

        try:
            given = ScanRequest.from_params(p)
            request = ScanRequest(
                int(given.nx),
                int(given.ny),
                float(given.dwell_s),
                pattern=given.pattern,
                x_range=given.x_range,
                y_range=given.y_range,
                settle_s=float(given.settle_s),
                filter=given.filter,
            )
            store = StoreOptions(
                resume=resume,
                flush_interval_s=float(self.config.get("flush_interval_s", 0.5)),
                resume_lock_wait_s=10.0,
            )
            res = run_scan(
                self._open_lab(),
                path,
                request,
                store,
                control=run.control,
                on_pixel=batch.add,
                on_state=on_state,
            )
        finally:
            batch.flush()
        state = res.state if res.state in ("complete", "aborted", "interrupted") else "failed"
        return {
            "type": "run",
            "run_id": run.id,
            "state": state,
            "pixels_done": res.pixels_done,
            "error": None if state != "failed" else res.error,
        }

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
                    run.control.interrupt()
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


def _self_check() -> None:
    """Import what every run needs before saying ``ready``: a worker that cannot (a
    shadowed package on ``sys.path``, issue 14 finding 1) reports ``fatal``, so ``/health``
    never calls a broken worker ready."""
    # deferred: a worker that cannot import these reports fatal instead of dying
    from fluxprobe.lab import run_acquisition, run_scan  # noqa: F401

    # deferred: a worker that cannot import these reports fatal instead of dying
    from fluxprobe.storage import AcquisitionWriter, ScanWriter  # noqa: F401


def main(conn: Connection, config: dict[str, Any]) -> None:
    """Entry point of the spawned worker process."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the daemon decides when we stop
    logging.basicConfig(
        level=config.get("log_level", "WARNING"),
        format="%(asctime)s %(levelname)s %(name)s [device worker]: %(message)s",
    )
    threading.Thread(target=_watch_parent, args=(config["parent_pid"],), daemon=True).start()
    worker = Worker(conn, config)
    try:
        _self_check()
        info = worker.open_devices()
    except Exception as exc:
        worker.close_devices()
        worker.send("fatal", _err(exc))
        return
    worker.send("ready", {**info, "pid": os.getpid()})
    worker.serve()
