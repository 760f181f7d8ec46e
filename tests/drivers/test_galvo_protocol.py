"""FLUXGALVO protocol: framing, and byte-level request → reply exchanges over a real pty."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from galvo_exchanges import IDN, LIM, MOVE, NOT_SETTLED, POS, SETTLED

from fluxprobe.drivers import galvo_protocol as gp
from fluxprobe.drivers.galvo_serial import SerialGalvo
from fluxprobe.errors import DeviceError, DeviceTimeout, InputError


def test_checksums_by_hand() -> None:
    # XOR of the payload bytes, e.g. "OK" = 0x4F ^ 0x4B = 0x04
    assert gp.checksum("OK") == 0x04
    assert gp.frame("OK") == b"OK*04\n"
    assert gp.frame("*IDN?") == b"*IDN?*56\n"
    assert gp.unframe(b"OK*04\r\n") == "OK"
    assert gp.frame("-10.0000 10.0000 -5.0000 5.0000") == LIM[1]


@pytest.mark.parametrize(
    ("line", "match"),
    [
        (b"OK*05\n", "checksum mismatch in line b'OK\\*05\\\\n': it says 05, payload gives 04"),
        (b"OK\n", "no '\\*XX' checksum"),
        (b"OK*G1\n", "not a valid ASCII frame"),
        (b"\xffK*04\n", "checksum mismatch|not a valid ASCII frame"),
    ],
)
def test_bad_frames(line: bytes, match: str) -> None:
    with pytest.raises(gp.FrameError, match=match):
        gp.unframe(line)


def test_connect_sends_idn_then_lim(expected_protocol) -> None:
    with expected_protocol([IDN, LIM]) as port:
        g = SerialGalvo(port, timeout_s=0.5)
        g.connect()
        ident = g._identity
        lim = g._limits
        g.close()
    assert ident == "FLUXGALVO,SIM,0001,1.0"
    assert (lim.x_min_deg, lim.x_max_deg, lim.y_min_deg, lim.y_max_deg) == (-10, 10, -5, 5)


def test_move_and_settle_bytes(expected_protocol) -> None:
    script = [
        IDN,
        LIM,
        MOVE,
        NOT_SETTLED,
        SETTLED,
        POS,
    ]
    with expected_protocol(script) as port:
        g = SerialGalvo(port, timeout_s=0.5, poll_interval_s=0.001)
        g.connect()
        g.move_to(1.5, -2.0)
        g.wait_settled(timeout_s=1.0)
        assert g.position() == (1.5, -2.0)
        g.close()


def test_move_beyond_limits_sends_nothing(expected_protocol) -> None:
    with expected_protocol([IDN, LIM]) as port:
        g = SerialGalvo(port)
        g.connect()
        with pytest.raises(InputError, match=r"\(0, 7\) deg is beyond the limits .*y in \[-5, 5\]"):
            g.move_to(0.0, 7.0)
        with pytest.raises(InputError, match="finite"):
            g.move_to(float("nan"), 0.0)
        g.close()


def test_garbled_reply_is_retried(expected_protocol) -> None:
    script = [
        IDN,
        LIM,
        (b"POS?*73\n", b"1.5000 -2.0000*0C\n"),  # wrong checksum
        POS,
    ]
    with expected_protocol(script) as port:
        g = SerialGalvo(port, retries=1)
        g.connect()
        assert g.position() == (1.5, -2.0)
        g.close()


def test_garbled_replies_only_name_the_checksum_mismatch(expected_protocol) -> None:
    garbled = (b"POS?*73\n", b"1.5000 -2.0000*0C\n")
    script = [IDN, LIM, garbled, garbled]
    with expected_protocol(script) as port:
        g = SerialGalvo(port, retries=1)
        g.connect()
        with pytest.raises(DeviceError, match="reply to 'POS\\?': checksum mismatch") as info:
            g.position()
        assert "\n" not in str(info.value)
        g.close()


def test_silence_is_a_one_line_timeout(expected_protocol) -> None:
    script = [IDN, LIM, (b"SETTLED?*64\n", None), (b"SETTLED?*64\n", None)]
    with expected_protocol(script) as port:
        g = SerialGalvo(port, timeout_s=0.1, retries=1)
        g.connect()
        with pytest.raises(DeviceTimeout) as info:
            g.settled()
        g.close()
    assert str(info.value) == (
        f"galvo on {port} did not answer 'SETTLED?' within 0.1 s (2 attempts)"
    )


def test_device_error_replies(expected_protocol) -> None:
    script = [
        IDN,
        LIM,
        (b"MOVE 9.0000 0.0000*18\n", gp.frame("ERR 4 target beyond limits")),
        (b"POS?*73\n", gp.frame("ERR 5 hardware fault")),
    ]
    with expected_protocol(script) as port:
        g = SerialGalvo(port)
        g.connect()
        with pytest.raises(InputError, match="ERR 4 target beyond limits"):
            g.move_to(9.0, 0.0)
        with pytest.raises(DeviceError, match="refused 'POS\\?': ERR 5 hardware fault"):
            g.position()
        g.close()


def test_not_a_galvo_controller(expected_protocol) -> None:
    with expected_protocol([(b"*IDN?*56\n", gp.frame("ACME,SCOPE,1,2"))]) as port:
        with pytest.raises(DeviceError, match="not a FLUXGALVO controller"):
            SerialGalvo(port).connect()


def test_unopenable_port() -> None:
    with pytest.raises(DeviceError, match="cannot open galvo port /nonexistent/tty"):
        SerialGalvo("/nonexistent/tty").connect()


def test_protocol_document_examples_are_valid_frames() -> None:
    doc = (Path(gp.__file__).parent / "GALVO_PROTOCOL.md").read_text()
    session = doc[doc.index("## Example session") :]
    lines = [ln[2:] for ln in session.splitlines() if ln[:2] in ("> ", "< ")]
    assert len(lines) == 12
    for line in lines:
        gp.unframe(line.encode() + b"\n")  # raises on a wrong checksum
    for wire in re.findall(r"`([^`]*\*[0-9A-F]{2})\\n`", doc):
        gp.unframe(wire.encode() + b"\n")
