"""FLUXGALVO line protocol: framing, checksums, commands and replies.

Every line, in both directions, is printable ASCII framed NMEA-style::

    <payload>*<XX>\\n

``XX`` is the XOR of all payload bytes as two upper-case hex digits, so a garbled line is
detected on either side.  The host sends one command and waits for exactly one reply
line.  Angles are mechanical mirror angles in degrees, sent with 4 decimals.

=================  ==========================================  ==============================
command            reply                                       meaning
=================  ==========================================  ==============================
``*IDN?``          ``FLUXGALVO,<model>,<serial>,<firmware>``    identity
``LIM?``           ``<x_min> <x_max> <y_min> <y_max>``          travel limits, degrees
``MOVE <x> <y>``   ``OK``                                      start an absolute move
``POS?``           ``<x> <y>``                                 current angles (also moving)
``SETTLED?``       ``1`` or ``0``                              move finished and settled
=================  ==========================================  ==============================

Errors are replied as ``ERR <code> <message>``:

====  =====================================================
code  meaning
====  =====================================================
1     request checksum mismatch (garbled request)
2     unknown command
3     bad argument (not two finite numbers)
4     target beyond the travel limits
5     hardware fault
====  =====================================================

Example (request and reply bytes)::

    > *IDN?*56\\n
    < FLUXGALVO,SIM,0001,1.0*01\\n
    > MOVE 1.5000 -2.0000*3A\\n
    < OK*04\\n

All commands are idempotent (``MOVE`` is absolute), so a host may resend any command whose
reply it did not receive intact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from fluxprobe.errors import DeviceError

__all__ = [
    "FrameError",
    "ErrorReply",
    "checksum",
    "frame",
    "unframe",
    "format_move",
    "parse_move",
    "parse_pair",
    "parse_limits",
    "format_number",
]

TERMINATOR = b"\n"
MAX_LINE_BYTES = 256

CMD_IDN = "*IDN?"
CMD_LIM = "LIM?"
CMD_MOVE = "MOVE"
CMD_POS = "POS?"
CMD_SETTLED = "SETTLED?"
REPLY_OK = "OK"

ERR_CHECKSUM = 1
ERR_UNKNOWN = 2
ERR_ARGUMENT = 3
ERR_LIMITS = 4
ERR_HARDWARE = 5


class FrameError(DeviceError):
    """A line that is not a valid frame (bad checksum, missing checksum, not ASCII)."""


@dataclass(frozen=True)
class ErrorReply:
    """An ``ERR <code> <message>`` reply."""

    code: int
    message: str


def checksum(payload: str | bytes) -> int:
    """XOR of the payload bytes."""
    data = payload.encode("ascii") if isinstance(payload, str) else payload
    out = 0
    for b in data:
        out ^= b
    return out


def frame(payload: str) -> bytes:
    """``payload`` as one framed line (bytes, terminator included)."""
    if "\n" in payload or "\r" in payload:
        raise ValueError(f"payload may not contain a line break: {payload!r}")
    return f"{payload}*{checksum(payload):02X}".encode("ascii") + TERMINATOR


def unframe(line: bytes) -> str:
    """The payload of one received line.

    Raises
    ------
    FrameError
        The checksum does not match, is missing, or the line is not ASCII; the message
        names the line and both checksums.
    """
    text = line.rstrip(b"\r\n")
    star = text.rfind(b"*")
    if star < 0 or len(text) - star != 3:
        raise FrameError(f"line {line!r} has no '*XX' checksum")
    payload, given = text[:star], text[star + 1 :]
    try:
        want = int(given, 16)
        payload_text = payload.decode("ascii")
    except (ValueError, UnicodeDecodeError):
        raise FrameError(f"line {line!r} is not a valid ASCII frame") from None
    got = checksum(payload)
    if got != want:
        raise FrameError(
            f"checksum mismatch in line {line!r}: it says {want:02X}, payload gives {got:02X}"
        )
    return payload_text


def format_number(v: float) -> str:
    return f"{v:.4f}"


def format_move(x_deg: float, y_deg: float) -> str:
    return f"{CMD_MOVE} {format_number(x_deg)} {format_number(y_deg)}"


def parse_error(payload: str) -> ErrorReply | None:
    """The error in an ``ERR`` reply, or None for any other payload."""
    if not payload.startswith("ERR"):
        return None
    parts = payload.split(" ", 2)
    try:
        code = int(parts[1])
    except (IndexError, ValueError):
        code = 0
    return ErrorReply(code, parts[2] if len(parts) > 2 else "")


def _floats(text: str, n: int) -> tuple[float, ...] | None:
    parts = text.split()
    if len(parts) != n:
        return None
    try:
        vals = tuple(float(p) for p in parts)
    except ValueError:
        return None
    return vals if all(math.isfinite(v) for v in vals) else None


def parse_move(payload: str) -> tuple[float, float] | None:
    """Target of a ``MOVE x y`` payload, None if the arguments are bad."""
    vals = _floats(payload[len(CMD_MOVE) :], 2)
    return None if vals is None else (vals[0], vals[1])


def parse_pair(payload: str) -> tuple[float, float] | None:
    vals = _floats(payload, 2)
    return None if vals is None else (vals[0], vals[1])


def parse_limits(payload: str) -> tuple[float, float, float, float] | None:
    vals = _floats(payload, 4)
    return None if vals is None else (vals[0], vals[1], vals[2], vals[3])
