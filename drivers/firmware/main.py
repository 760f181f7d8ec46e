# ruff: noqa: UP031  (%-formatting: the one string formatting every MicroPython build has)
# FLUXGALVO reference controller firmware, protocol version 1.0 (MicroPython, RP2040).
#
# The device side of drivers/GALVO_PROTOCOL.md: lines "<payload>*<XX>\n" with an XOR
# checksum, one reply per request; *IDN?, LIM?, MOVE x y, POS?, SETTLED?; errors
# ERR 1..5 with the simulated controller's messages.  Pins and the analogue stage live
# in galvo_hw.py; this file is plain Python that also runs under CPython (the tests
# import it with a stub machine module).
#
# Markers.  When a move has settled, the controller pulses the PIXEL marker (the start
# of a pixel: the host starts counting a pixel's dwell only after SETTLED? says 1, and the
# pulse comes before that reply can), and with it the LINE marker when the move starts a
# line: its y target differs from the previous move's (raster and serpentine rows both
# change y between lines) or it is the first move since power-up.
#
# Flash: copy main.py and galvo_hw.py to the Pico's filesystem (mpremote cp main.py
# galvo_hw.py :) and reset; main.py runs at boot.

import math

import galvo_hw as hw

FIRMWARE = "1.0"
MAX_LINE_BYTES = 256

CMD_IDN = "*IDN?"
CMD_LIM = "LIM?"
CMD_MOVE = "MOVE"
CMD_POS = "POS?"
CMD_SETTLED = "SETTLED?"

ERR_CHECKSUM = 1
ERR_UNKNOWN = 2
ERR_ARGUMENT = 3
ERR_LIMITS = 4
ERR_HARDWARE = 5


def checksum(data):
    """XOR of the bytes of ``data``."""
    out = 0
    for b in data:
        out ^= b
    return out


def frame(payload):
    """``payload`` (str) as one framed reply line (bytes)."""
    return (payload + "*%02X\n" % checksum(payload.encode())).encode()


def unframe(line):
    """The payload (str) of a request line, or None if its frame or checksum is bad."""
    text = line.rstrip(b"\r\n")
    star = text.rfind(b"*")
    if star < 0 or len(text) - star != 3:
        return None
    try:
        want = int(text[star + 1 :].decode(), 16)
        payload = text[:star].decode()
    except (ValueError, UnicodeError):
        return None
    for b in text[:star]:
        if b > 0x7F:  # ASCII only, as the host's frames
            return None
    if checksum(text[:star]) != want:
        return None
    return payload


def _numbers(text, n):
    parts = text.split()
    if len(parts) != n:
        return None
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        return None
    for v in vals:
        if not math.isfinite(v):
            return None
    return vals


def _fmt(v):
    return "%.4f" % v


class Controller:
    """Protocol state and motion model of one two-axis controller.

    ``board`` offers ``write_angles(x, y)`` and ``pulse_markers(line_start)``; the clock
    is galvo_hw's ``ticks_us``.  A move writes the target to the DAC at once (the galvo's
    servo does the motion) and counts as settled ``SETTLE_BASE_US + SETTLE_PER_DEG_US *
    max(|dx|, |dy|)`` later; POS? reports the straight line between start and target
    over that time, as the simulated controller does.
    """

    def __init__(self, board, limits=None, model=None, serial=None):
        self.board = board
        self.limits = tuple(limits or hw.LIMITS_DEG)
        self.model = model or hw.MODEL
        self.serial = serial or hw.SERIAL
        self.start = (0.0, 0.0)
        self.target = (0.0, 0.0)
        self.t_move = hw.ticks_us()
        self.duration_us = 0
        self.marked = True  # the power-up position is no pixel
        self.line_start = True  # the first move since power-up starts a line
        self.last_y = None
        self.fault = None  # a hardware fault message: every command answers ERR 5
        self.rx = b""  # a request line received in part
        board.write_angles(0.0, 0.0)

    # --- motion -----------------------------------------------------------------------
    def _elapsed_us(self, now):
        return hw.ticks_diff(now, self.t_move)

    def position(self, now=None):
        now = hw.ticks_us() if now is None else now
        if self.duration_us <= 0:
            return self.target
        f = self._elapsed_us(now) / self.duration_us
        if f >= 1:
            return self.target
        (x0, y0), (x1, y1) = self.start, self.target
        return (x0 + f * (x1 - x0), y0 + f * (y1 - y0))

    def settled(self, now=None):
        now = hw.ticks_us() if now is None else now
        return self._elapsed_us(now) >= self.duration_us

    def move(self, x, y):
        now = hw.ticks_us()
        start = self.position(now)
        step = max(abs(x - start[0]), abs(y - start[1]))
        try:
            self.board.write_angles(x, y)
        except OSError as exc:  # the DAC did not take the frame: stop until reset
            self.fault = "DAC write failed: %s" % exc
            return False
        self.start, self.target = start, (x, y)
        self.t_move = now
        self.duration_us = int(hw.SETTLE_BASE_US + hw.SETTLE_PER_DEG_US * step)
        self.line_start = self.line_start or self.last_y is None or y != self.last_y
        self.last_y = y
        self.marked = False
        return True

    def poll(self):
        """Pulse the markers of a move that has settled (call often; also before replies)."""
        if not self.marked and self.settled():
            self.board.pulse_markers(self.line_start)
            self.marked = True
            self.line_start = False

    # --- protocol ---------------------------------------------------------------------------
    def handle(self, line):
        """Reply bytes for one request line (terminator included or not)."""
        self.poll()  # a settled move is marked before any reply (SETTLED? 1 comes after)
        payload = unframe(line)
        if payload is None:
            return frame("ERR %d checksum mismatch" % ERR_CHECKSUM)
        if self.fault is not None:
            return frame("ERR %d %s" % (ERR_HARDWARE, self.fault))
        return frame(self.answer(payload))

    def answer(self, payload):
        if payload == CMD_IDN:
            return "FLUXGALVO,%s,%s,%s" % (self.model, self.serial, FIRMWARE)
        if payload == CMD_LIM:
            return " ".join(_fmt(v) for v in self.limits)
        if payload == CMD_POS:
            return " ".join(_fmt(v) for v in self.position())
        if payload == CMD_SETTLED:
            return "1" if self.settled() and self.marked else "0"
        if payload.startswith(CMD_MOVE + " "):
            target = _numbers(payload[len(CMD_MOVE) :], 2)
            if target is None:
                return "ERR %d MOVE needs two finite numbers" % ERR_ARGUMENT
            x, y = target
            x0, x1, y0, y1 = self.limits
            if not (x0 <= x <= x1 and y0 <= y <= y1):
                return "ERR %d target beyond limits" % ERR_LIMITS
            if not self.move(x, y):
                return "ERR %d %s" % (ERR_HARDWARE, self.fault)
            return "OK"
        return "ERR %d unknown command" % ERR_UNKNOWN

    # --- main loop ---------------------------------------------------------------------------
    def run(self, link, keep_running=None, idle=None):
        """Serve requests from ``link`` (``any()``, ``read(n)``, ``write(b)``) forever, or
        while ``keep_running()`` is true."""
        while keep_running is None or keep_running():
            n = link.any()
            if n:
                buf = self.rx + (link.read(n) or b"")
                i = buf.find(b"\n")
                while i >= 0:
                    line, buf = buf[: i + 1], buf[i + 1 :]
                    link.write(self.handle(line))
                    i = buf.find(b"\n")
                self.rx = b"" if len(buf) > MAX_LINE_BYTES else buf  # as the simulator
            else:
                self.poll()
                if idle is not None:
                    idle()


def main():
    board = hw.Board()
    Controller(board).run(board.link)


if __name__ == "__main__":
    main()
