"""FLUXGALVO request → reply bytes shared by the host-driver tests and the device tests.

The host tests (``test_galvo_protocol.py``) script these replies on a pty and check the
driver's requests byte for byte; the device tests (``test_galvo_devices.py``) send the
same requests to every device implementation (the simulated controller, the firmware)
and check their replies byte for byte.
"""

from __future__ import annotations

from pathlib import Path

from fluxprobe.drivers import galvo_protocol as gp

IDN = (b"*IDN?*56\n", b"FLUXGALVO,SIM,0001,1.0*01\n")
LIM = (b"LIM?*77\n", b"-10.0000 10.0000 -5.0000 5.0000*20\n")
#: the travel limits the LIM reply above states
LIMITS = (-10.0, 10.0, -5.0, 5.0)
MOVE = (b"MOVE 1.5000 -2.0000*3A\n", b"OK*04\n")
NOT_SETTLED = (b"SETTLED?*64\n", b"0*30\n")
SETTLED = (b"SETTLED?*64\n", b"1*31\n")
POS = (b"POS?*73\n", b"1.5000 -2.0000*0B\n")
#: a garbled request (wrong checksum) and the device's answer
GARBLED = (b"POS?*00\n", b"ERR 1 checksum mismatch*5D\n")

WAIT = None  # a step of a device script: let the last move settle


def idn(model: str, serial: str, firmware: str = "1.0") -> tuple[bytes, bytes]:
    """The identity exchange of a device with this model and serial."""
    return IDN[0], gp.frame(f"FLUXGALVO,{model},{serial},{firmware}")


def device_script(model: str, serial: str) -> list:
    """Requests and replies of a device with :data:`LIMITS`, from power-up; ``WAIT``
    steps let the last move settle."""
    return [
        idn(model, serial),
        LIM,
        (b"POS?*73\n", gp.frame("0.0000 0.0000")),
        (b"SETTLED?*64\n", b"1*31\n"),
        MOVE,
        NOT_SETTLED,
        WAIT,
        SETTLED,
        POS,
        (gp.frame("MOVE 0.0000 7.0000"), gp.frame("ERR 4 target beyond limits")),
        (gp.frame("MOVE -10.0001 0.0000"), gp.frame("ERR 4 target beyond limits")),
        GARBLED,
        (b"POS?\n", gp.frame("ERR 1 checksum mismatch")),
        (gp.frame("JUMP"), gp.frame("ERR 2 unknown command")),
        (gp.frame("MOVE 1.0 nan"), gp.frame("ERR 3 MOVE needs two finite numbers")),
        (gp.frame("MOVE 1.0"), gp.frame("ERR 3 MOVE needs two finite numbers")),
        (gp.frame("MOVE a b"), gp.frame("ERR 3 MOVE needs two finite numbers")),
        (b"POS?*73\r\n", POS[1]),  # a CR before the LF is tolerated
        (gp.frame("MOVE -10.0000 5.0000"), b"OK*04\n"),  # the limits are inclusive
        WAIT,
        (b"POS?*73\n", gp.frame("-10.0000 5.0000")),
    ]


def document_session() -> list:
    """The example session of ``drivers/GALVO_PROTOCOL.md`` as (request, reply) pairs,
    with a ``WAIT`` between two ``SETTLED?`` that first answer 0 and then 1."""
    doc = (Path(gp.__file__).parent / "GALVO_PROTOCOL.md").read_text()
    session = doc[doc.index("## Example session") :]
    lines = [ln[2:].encode() + b"\n" for ln in session.splitlines() if ln[:2] in ("> ", "< ")]
    pairs = list(zip(lines[0::2], lines[1::2]))
    out: list = []
    for req, reply in pairs:
        if out and req == b"SETTLED?*64\n" and reply == SETTLED[1] and out[-1] == NOT_SETTLED:
            out.append(WAIT)
        out.append((req, reply))
    return out
