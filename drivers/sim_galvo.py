"""A simulated FLUXGALVO controller on a pseudo-terminal.

:class:`SimulatedGalvoController` opens a pty pair (``os.openpty``) and answers the
protocol of :mod:`drivers.galvo_protocol` from a background thread on the master side;
the driver opens the slave with pyserial exactly as it opens a real port::

    with SimulatedGalvoController() as sim:
        galvo = SerialGalvo(sim.port)

Motion: a move runs linearly from the current angles to the target in
``settle_base_s + settle_per_deg_s · max(|dx|, |dy|)`` seconds, then reports settled;
the optional ``listener(x_deg, y_deg)`` is called with the target when it has settled
(the simulated lab uses it to point a photon source), and ``SETTLED?`` answers 1 only once
it has been called, so a host that starts measuring on "settled" never races it.

Markers: the optional ``marker_output(line_start)`` is called right after the listener,
as the reference firmware (``drivers/firmware``) pulses its pixel marker, with
``line_start`` true for the first move and for every move whose y target differs from the
previous move's (the firmware's line marker).

Fault injection (attributes, safe to set from any thread): ``silent`` (stop answering →
the host times out), ``garble_replies`` (corrupt the next n replies, −1: all; the
checksum no longer matches), ``error_replies`` (answer the next n commands with
``ERR 5 injected fault``).
"""

from __future__ import annotations

import logging
import os
import select
import threading
import time
import tty
from collections.abc import Callable

from fluxprobe.errors import DeviceError

from . import galvo_protocol as gp
from .galvo import GalvoLimits

__all__ = ["SimulatedGalvoController"]

logger = logging.getLogger(__name__)


class SimulatedGalvoController:
    """Device side of a simulated two-axis galvo controller.

    Parameters
    ----------
    limits : GalvoLimits
        Travel limits in degrees (default ±10° on both axes).
    settle_base_s : float
        Settle time of any move, seconds.
    settle_per_deg_s : float
        Extra settle time per degree of the larger axis step, seconds.
    serial : str
        Serial number in the identity string.
    listener : callable, optional
        Called as ``listener(x_deg, y_deg)`` once a move has settled.
    marker_output : callable, optional
        Called as ``marker_output(line_start)`` once a move has settled (the pixel and
        line markers of the module docstring).
    """

    MODEL = "SIM"
    FIRMWARE = "1.0"

    def __init__(
        self,
        *,
        limits: GalvoLimits | None = None,
        settle_base_s: float = 0.002,
        settle_per_deg_s: float = 0.0005,
        serial: str = "0001",
        listener: Callable[[float, float], None] | None = None,
        marker_output: Callable[[bool], None] | None = None,
    ) -> None:
        self.marker_output = marker_output
        self._line_start = True
        self._last_y: float | None = None
        self.limits = limits or GalvoLimits(-10.0, 10.0, -10.0, 10.0)
        self.settle_base_s = float(settle_base_s)
        self.settle_per_deg_s = float(settle_per_deg_s)
        self.serial = serial
        self.listener = listener
        self.silent = False
        self.garble_replies = 0
        self.error_replies = 0
        self.requests: list[bytes] = []
        self._lock = threading.Lock()
        self._start = (0.0, 0.0)
        self._target = (0.0, 0.0)
        self._t_move = 0.0
        self._duration = 0.0
        self._notified = True
        self._master: int | None = None
        self._slave: int | None = None
        self._wake_r = self._wake_w = -1
        self._thread: threading.Thread | None = None
        self.port = ""

    # --- life cycle -------------------------------------------------------------------

    def start(self) -> SimulatedGalvoController:
        """Open the pty and start answering; returns self (``port`` is the slave name)."""
        if self._thread is not None:
            return self
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.port = os.ttyname(self._slave)
        self._wake_r, self._wake_w = os.pipe()
        self._thread = threading.Thread(target=self._run, name="sim-galvo", daemon=True)
        self._thread.start()
        logger.info("simulated galvo listening on %s", self.port)
        return self

    def stop(self) -> None:
        """Stop the thread and close the pty (idempotent)."""
        thread, self._thread = self._thread, None
        if thread is None:
            return
        os.write(self._wake_w, b"x")
        thread.join(timeout=2.0)
        for fd in (self._master, self._slave, self._wake_r, self._wake_w):
            if fd is not None and fd >= 0:
                os.close(fd)
        self._master = self._slave = None
        self._wake_r = self._wake_w = -1

    def __enter__(self) -> SimulatedGalvoController:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # --- motion model -------------------------------------------------------------------

    def _position(self, now: float) -> tuple[float, float]:
        if self._duration <= 0:
            return self._target
        f = min(1.0, (now - self._t_move) / self._duration)
        (x0, y0), (x1, y1) = self._start, self._target
        return (x0 + f * (x1 - x0), y0 + f * (y1 - y0))

    def _settled(self, now: float) -> bool:
        return now >= self._t_move + self._duration

    def position(self) -> tuple[float, float]:
        """Current simulated angles (degrees)."""
        with self._lock:
            return self._position(time.monotonic())

    def _move(self, x: float, y: float) -> None:
        now = time.monotonic()
        self._start = self._position(now)
        step = max(abs(x - self._start[0]), abs(y - self._start[1]))
        self._target = (x, y)
        self._t_move = now
        self._duration = self.settle_base_s + self.settle_per_deg_s * step
        self._notified = False
        self._line_start = self._line_start or self._last_y is None or y != self._last_y
        self._last_y = y

    # --- protocol -------------------------------------------------------------------------

    def handle(self, line: bytes) -> bytes | None:
        """Reply bytes for one request line (None: say nothing)."""
        with self._lock:
            self.requests.append(line)
            if self.silent:
                return None
            try:
                payload = gp.unframe(line)
            except DeviceError:
                return gp.frame(f"ERR {gp.ERR_CHECKSUM} checksum mismatch")
            if self.error_replies:
                self.error_replies -= 1
                reply = f"ERR {gp.ERR_HARDWARE} injected fault"
            else:
                reply = self._answer(payload)
            out = gp.frame(reply)
            if self.garble_replies:
                if self.garble_replies > 0:
                    self.garble_replies -= 1
                out = bytes([out[0] ^ 0x01]) + out[1:]  # one flipped bit, old checksum
            return out

    def _answer(self, payload: str) -> str:
        now = time.monotonic()
        if payload == gp.CMD_IDN:
            return f"FLUXGALVO,{self.MODEL},{self.serial},{self.FIRMWARE}"
        if payload == gp.CMD_LIM:
            lim = self.limits
            return " ".join(
                gp.format_number(v)
                for v in (lim.x_min_deg, lim.x_max_deg, lim.y_min_deg, lim.y_max_deg)
            )
        if payload == gp.CMD_POS:
            return " ".join(gp.format_number(v) for v in self._position(now))
        if payload == gp.CMD_SETTLED:
            # with a listener, "settled" also means the listener has been told (the host
            # may start measuring right after; the photon source must point there already)
            told = self._notified or (self.listener is None and self.marker_output is None)
            return "1" if self._settled(now) and told else "0"
        if payload.startswith(gp.CMD_MOVE + " "):
            target = gp.parse_move(payload)
            if target is None:
                return f"ERR {gp.ERR_ARGUMENT} MOVE needs two finite numbers"
            if not self.limits.contains(*target):
                return f"ERR {gp.ERR_LIMITS} target beyond limits"
            self._move(*target)
            return gp.REPLY_OK
        return f"ERR {gp.ERR_UNKNOWN} unknown command"

    def _notify(self) -> float | None:
        """Call the listener for a settled move; seconds until the next settle or None."""
        with self._lock:
            if self._notified:
                return None
            now = time.monotonic()
            if not self._settled(now):
                return self._t_move + self._duration - now
            self._notified = True
            target = self._target
            line_start, self._line_start = self._line_start, False
        if self.listener is not None:
            try:
                self.listener(*target)
            except Exception:  # a faulty listener must not kill the controller
                logger.exception("galvo position listener failed")
        if self.marker_output is not None:
            try:
                self.marker_output(line_start)
            except Exception:
                logger.exception("galvo marker output failed")
        return None

    def _run(self) -> None:
        assert self._master is not None
        buf = b""
        while True:
            wait = self._notify()
            ready, _, _ = select.select(
                [self._master, self._wake_r], [], [], 0.2 if wait is None else max(wait, 0)
            )
            if self._wake_r in ready:
                return
            if self._master not in ready:
                continue
            try:
                chunk = os.read(self._master, 4096)
            except OSError:  # slave side gone
                time.sleep(0.01)
                continue
            buf += chunk
            while gp.TERMINATOR in buf:
                line, buf = buf.split(gp.TERMINATOR, 1)
                self._notify()  # a settled move tells the listener before any reply
                reply = self.handle(line + gp.TERMINATOR)
                if reply:
                    os.write(self._master, reply)
            if len(buf) > gp.MAX_LINE_BYTES:
                buf = b""
