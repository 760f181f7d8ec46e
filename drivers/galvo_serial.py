"""Galvo controller over a serial line with pyserial, speaking the FLUXGALVO protocol.

The protocol (framing, checksums, commands, error codes) is documented in
:mod:`drivers.galvo_protocol` and ``drivers/GALVO_PROTOCOL.md``.  Behaviour here:

- every read has a timeout (``timeout_s``); a command that gets no intact reply is
  resent up to ``retries`` times (all commands are idempotent, ``MOVE`` is absolute);
  the input buffer is flushed before each attempt so a late reply cannot be taken for
  the answer to the next command;
- no reply at all → :class:`~probing.errors.DeviceTimeout`; garbled replies only →
  :class:`~probing.errors.DeviceError` naming the checksum mismatch; ``ERR 4`` →
  :class:`~probing.errors.InputError`, other ``ERR`` replies → ``DeviceError``;
- targets beyond the limits are refused before anything is sent (``InputError``);
- ``serial.SerialException`` becomes ``DeviceError`` when opening and
  ``DeviceDisconnected`` afterwards (``raise ... from exc``).
"""

from __future__ import annotations

import logging
import math
import numbers
import time

import serial

from fluxprobe.errors import DeviceDisconnected, DeviceError, DeviceTimeout, InputError

from . import galvo_protocol as gp
from .galvo import Galvo, GalvoLimits

__all__ = ["SerialGalvo"]

logger = logging.getLogger(__name__)


class SerialGalvo(Galvo):
    """FLUXGALVO controller on a serial port.

    Parameters
    ----------
    port : str
        Serial device (``/dev/ttyUSB0``, a pty name, ...).
    baudrate : int
        Line speed.
    timeout_s : float
        Time to wait for each reply line.
    retries : int
        Extra attempts for a command without an intact reply.
    poll_interval_s : float
        Interval of ``SETTLED?`` polls in :meth:`wait_settled`.
    """

    def __init__(
        self,
        port: str,
        *,
        baudrate: int = 115200,
        timeout_s: float = 0.5,
        retries: int = 2,
        poll_interval_s: float = 0.002,
    ) -> None:
        if not timeout_s > 0:
            raise InputError(f"timeout_s must be > 0, got {timeout_s}")
        if not 0 <= retries <= 10:
            raise InputError(f"retries must be 0..10, got {retries}")
        self.port = port
        self.baudrate = int(baudrate)
        self.timeout_s = float(timeout_s)
        self.retries = int(retries)
        self.poll_interval_s = float(poll_interval_s)
        self._serial: serial.Serial | None = None
        self._identity: str | None = None
        self._limits: GalvoLimits | None = None

    # --- transport --------------------------------------------------------------------

    def _link(self) -> serial.Serial:
        if self._serial is None:
            raise DeviceError(f"galvo on {self.port} is not connected (call connect first)")
        return self._serial

    def _exchange(self, request: bytes) -> bytes:
        """Send one line and read one reply line (b'' on timeout)."""
        link = self._link()
        try:
            link.reset_input_buffer()
            link.write(request)
            link.flush()
            return link.read_until(gp.TERMINATOR, gp.MAX_LINE_BYTES)
        except serial.SerialTimeoutException as exc:
            raise DeviceTimeout(
                f"galvo on {self.port}: writing {request!r} timed out after {self.timeout_s:g} s"
            ) from exc
        except (serial.SerialException, OSError) as exc:
            raise DeviceDisconnected(f"galvo serial link {self.port} lost: {exc}") from exc

    def command(self, payload: str) -> str:
        """Send ``payload``, return the reply payload (retrying up to ``retries`` times).

        Raises
        ------
        DeviceTimeout
            No reply line in ``timeout_s`` on every attempt.
        DeviceError
            Garbled replies on every attempt (names the checksum mismatch), or an
            ``ERR`` reply.
        InputError
            ``ERR 4`` (target beyond limits).
        """
        request = gp.frame(payload)
        attempts = 1 + self.retries
        last: DeviceError | None = None
        for attempt in range(1, attempts + 1):
            line = self._exchange(request)
            if not line.endswith(gp.TERMINATOR):
                last = DeviceTimeout(
                    f"galvo on {self.port} did not answer {payload!r} within "
                    f"{self.timeout_s:g} s ({attempts} attempts)"
                )
                # a retry is routine; the final failure is raised, a late success warned
                logger.info("galvo: no reply to %r (attempt %d/%d)", payload, attempt, attempts)
                continue
            try:
                reply = gp.unframe(line)
            except gp.FrameError as exc:
                last = DeviceError(f"galvo on {self.port}, reply to {payload!r}: {exc}")
                logger.info("galvo: %s (attempt %d/%d)", exc, attempt, attempts)
                continue
            err = gp.parse_error(reply)
            if err is None:
                if attempt > 1:
                    logger.warning("galvo: %r answered after %d attempts", payload, attempt)
                return reply
            if err.code == gp.ERR_CHECKSUM and attempt < attempts:
                logger.info("galvo: request %r arrived garbled, resending", payload)
                last = DeviceError(f"galvo on {self.port} received {payload!r} garbled")
                continue
            msg = f"galvo on {self.port} refused {payload!r}: ERR {err.code} {err.message}"
            if err.code == gp.ERR_LIMITS:
                raise InputError(msg)
            raise DeviceError(msg)
        assert last is not None
        raise last

    # --- Galvo interface ----------------------------------------------------------------

    def connect(self) -> None:
        if self._serial is not None:
            return
        try:
            self._serial = serial.Serial(
                self.port,
                self.baudrate,
                timeout=self.timeout_s,
                write_timeout=self.timeout_s,
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            raise DeviceError(f"cannot open galvo port {self.port}: {exc}") from exc
        try:
            self._identity = self.identify()
            if not self._identity.startswith("FLUXGALVO,"):
                raise DeviceError(
                    f"device on {self.port} is not a FLUXGALVO controller: {self._identity!r}"
                )
            self._limits = self.limits()
        except DeviceError:
            self.close()
            raise
        logger.info("connected galvo %s on %s, limits %s", self._identity, self.port, self._limits)

    def identify(self) -> str:
        return self.command(gp.CMD_IDN)

    def limits(self) -> GalvoLimits:
        reply = self.command(gp.CMD_LIM)
        vals = gp.parse_limits(reply)
        if vals is None:
            raise DeviceError(f"galvo on {self.port}: malformed LIM? reply {reply!r}")
        self._limits = GalvoLimits(*vals)
        return self._limits

    def move_to(self, x_deg: float, y_deg: float) -> None:
        lim = self._limits if self._limits is not None else self.limits()
        lim.check(x_deg, y_deg)
        reply = self.command(gp.format_move(x_deg, y_deg))
        if reply != gp.REPLY_OK:
            raise DeviceError(f"galvo on {self.port}: unexpected reply {reply!r} to MOVE")

    def settled(self) -> bool:
        reply = self.command(gp.CMD_SETTLED)
        if reply not in ("0", "1"):
            raise DeviceError(f"galvo on {self.port}: malformed SETTLED? reply {reply!r}")
        return reply == "1"

    def wait_settled(self, timeout_s: float = 1.0) -> None:
        if not (isinstance(timeout_s, numbers.Real) and math.isfinite(timeout_s) and timeout_s > 0):
            raise InputError(f"timeout_s must be a finite number > 0, got {timeout_s!r}")
        deadline = time.monotonic() + timeout_s
        while not self.settled():
            if time.monotonic() >= deadline:
                x, y = self.position()
                raise DeviceTimeout(
                    f"galvo on {self.port} did not settle within {timeout_s:g} s "
                    f"(at {x:g}, {y:g} deg)"
                )
            time.sleep(self.poll_interval_s)

    def position(self) -> tuple[float, float]:
        reply = self.command(gp.CMD_POS)
        pos = gp.parse_pair(reply)
        if pos is None:
            raise DeviceError(f"galvo on {self.port}: malformed POS? reply {reply!r}")
        return pos

    def close(self) -> None:
        link, self._serial = self._serial, None
        if link is not None:
            try:
                link.close()
            except (serial.SerialException, OSError):
                logger.debug("ignoring error while closing %s", self.port, exc_info=True)
