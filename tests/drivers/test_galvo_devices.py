"""Every FLUXGALVO device answers the same requests with the same bytes.

Two implementations of the device side: the simulated controller
(:mod:`drivers.sim_galvo`) and the reference firmware (``drivers/firmware``, run under
CPython with its pins stubbed, see ``firmware_harness.py``).  Both get the request bytes
of ``galvo_exchanges.py`` (those the host-driver tests script) and of the protocol
document's example session, and must reply byte for byte; then the real host driver
(pyserial on a pty) drives each through connect, move, settle and the refusals.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager

import pytest
from firmware_harness import load_firmware, serve_on_pty
from galvo_exchanges import GARBLED, LIMITS, WAIT, device_script, document_session

from fluxprobe.drivers import GalvoLimits, SimulatedGalvoController
from fluxprobe.drivers.galvo_serial import SerialGalvo
from fluxprobe.errors import DeviceError, InputError

SIM_SETTLE_S = 0.05


class SimDevice:
    model, serial = "SIM", "0001"

    def __init__(self, limits) -> None:
        self.sim = SimulatedGalvoController(
            limits=GalvoLimits(*limits), settle_base_s=SIM_SETTLE_S, settle_per_deg_s=0.0
        )

    def request(self, line: bytes) -> bytes:
        return self.sim.handle(line)

    def wait_settled(self) -> None:
        time.sleep(SIM_SETTLE_S * 1.5)


class FirmwareDevice:
    def __init__(self, fw) -> None:
        self.fw = fw
        self.model, self.serial = fw.hw.MODEL, fw.hw.SERIAL

    def request(self, line: bytes) -> bytes:
        return self.fw.request(line)

    def wait_settled(self) -> None:
        self.fw.utime.advance(self.fw.hw.SETTLE_BASE_US + 30 * self.fw.hw.SETTLE_PER_DEG_US)


@contextmanager
def device(kind: str, limits) -> Iterator[object]:
    if kind == "sim":
        yield SimDevice(limits)
    else:
        with load_firmware(limits=limits) as fw:
            yield FirmwareDevice(fw)


def run_script(dev, script) -> None:
    for step in script:
        if step is WAIT:
            dev.wait_settled()
            continue
        request, want = step
        got = dev.request(request)
        assert got == want, f"{request!r}: got {got!r}, want {want!r}"


@pytest.mark.parametrize("kind", ["sim", "firmware"])
def test_device_script_byte_for_byte(kind: str) -> None:
    with device(kind, LIMITS) as dev:
        run_script(dev, device_script(dev.model, dev.serial))


@pytest.mark.parametrize("kind", ["sim", "firmware"])
def test_protocol_document_session(kind: str) -> None:
    session = document_session()
    assert len(session) == 7 and session[-1][0] == b"POS?*73\n"  # 6 exchanges and a WAIT
    with device(kind, (-10.0, 10.0, -10.0, 10.0)) as dev:
        ident = session[0]
        if kind != "sim":  # the document's session is the simulator's identity
            from galvo_exchanges import idn

            ident = idn(dev.model, dev.serial)
        run_script(dev, [ident, *session[1:]])


@contextmanager
def host_on(kind: str) -> Iterator[tuple[SerialGalvo, object]]:
    """The host driver connected over a pty to a device of ``kind``."""
    if kind == "sim":
        sim = SimulatedGalvoController(
            limits=GalvoLimits(*LIMITS), settle_base_s=0.002, settle_per_deg_s=0.001
        )
        with sim:
            g = SerialGalvo(sim.port, timeout_s=0.5, retries=1, poll_interval_s=0.001)
            g.connect()
            yield g, sim
            g.close()
    else:
        with load_firmware(real_clock=True, limits=LIMITS) as fw, serve_on_pty(fw) as port:
            g = SerialGalvo(port, timeout_s=0.5, retries=1, poll_interval_s=0.001)
            g.connect()
            yield g, fw
            g.close()


@pytest.mark.parametrize("kind", ["sim", "firmware"])
def test_host_driver_end_to_end(kind: str) -> None:
    with host_on(kind) as (g, _dev):
        assert g.identify().startswith("FLUXGALVO,")
        assert g.limits() == GalvoLimits(*LIMITS)
        g.move_and_settle(2.5, -1.25, timeout_s=1.0)
        assert g.position() == (2.5, -1.25)
        with pytest.raises(InputError, match="beyond the limits"):
            g.move_to(0.0, 6.0)  # refused by the host before sending
        with pytest.raises(InputError, match="ERR 4 target beyond limits"):
            g.command("MOVE 0.0000 6.0000")  # and by the device
        with pytest.raises(DeviceError, match="ERR 2 unknown command"):
            g.command("JUMP")
        link = g._serial
        link.write(GARBLED[0])
        assert link.read_until(b"\n") == GARBLED[1]
        assert g.position() == (2.5, -1.25)
