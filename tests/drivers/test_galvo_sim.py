"""The serial galvo driver against the simulated controller on a pty (pyserial end to end)."""

from __future__ import annotations

import threading
import time

import pytest

from fluxprobe.drivers import GalvoLimits, SimulatedGalvoController
from fluxprobe.drivers.galvo_serial import SerialGalvo
from fluxprobe.errors import DeviceError, DeviceTimeout, InputError


@pytest.fixture
def rig():
    settled_at: list[tuple[float, float]] = []
    event = threading.Event()

    def listener(x: float, y: float) -> None:
        settled_at.append((x, y))
        event.set()

    sim = SimulatedGalvoController(
        limits=GalvoLimits(-10, 10, -8, 8),
        settle_base_s=0.002,
        settle_per_deg_s=0.01,
        listener=listener,
    )
    with sim:
        galvo = SerialGalvo(sim.port, timeout_s=0.1, retries=1, poll_interval_s=0.001)
        galvo.connect()
        yield galvo, sim, settled_at, event
        galvo.close()


def test_identity_limits_and_motion(rig) -> None:
    galvo, sim, settled_at, event = rig
    assert galvo.identify() == "FLUXGALVO,SIM,0001,1.0"
    assert galvo.limits() == GalvoLimits(-10, 10, -8, 8)
    t0 = time.monotonic()
    galvo.move_to(8.0, -4.0)  # 8 deg step: 2 ms + 8 * 10 ms = 82 ms to settle
    x, y = galvo.position()
    assert 0 < x < 8.0 and -4.0 < y < 0  # moving
    galvo.wait_settled(timeout_s=1.0)
    took_s = time.monotonic() - t0
    assert 0.080 <= took_s < 1.0
    assert galvo.position() == (8.0, -4.0)
    assert event.wait(1.0) and settled_at == [(8.0, -4.0)]


def test_settle_time_grows_with_step(rig) -> None:
    galvo, *_ = rig

    def settle(x: float) -> float:
        t0 = time.monotonic()
        galvo.move_and_settle(x, 0.0, timeout_s=1.0)
        return time.monotonic() - t0

    settle(0.0)
    small = settle(0.5)  # 7 ms
    large = settle(-9.5)  # 102 ms
    assert large >= 0.100 and small < large


def test_wait_settled_times_out(rig) -> None:
    galvo, *_ = rig
    galvo.move_to(9.0, 0.0)  # 92 ms
    with pytest.raises(DeviceTimeout, match=r"did not settle within 0.01 s \(at "):
        galvo.wait_settled(timeout_s=0.01)


def test_limits_are_enforced_before_and_by_the_device(rig) -> None:
    galvo, sim, *_ = rig
    n = len(sim.requests)
    with pytest.raises(InputError, match="beyond the limits"):
        galvo.move_to(10.5, 0.0)
    assert len(sim.requests) == n  # refused before anything was sent
    with pytest.raises(InputError, match="ERR 4"):
        galvo.command("MOVE 10.5000 0.0000")  # the device refuses too
    with pytest.raises(DeviceError, match="ERR 2 unknown command"):
        galvo.command("JUMP")


def test_serial_timeout_is_one_clear_line(rig) -> None:
    galvo, sim, *_ = rig
    sim.silent = True
    t0 = time.monotonic()
    with pytest.raises(DeviceTimeout) as info:
        galvo.position()
    assert time.monotonic() - t0 < 0.5  # 2 attempts x 0.1 s
    assert str(info.value) == f"galvo on {sim.port} did not answer 'POS?' within 0.1 s (2 attempts)"
    sim.silent = False
    assert galvo.position() == (0.0, 0.0)  # recovers; no stale reply is mistaken


def test_garbled_reply_names_the_checksum_mismatch(rig) -> None:
    galvo, sim, *_ = rig
    sim.garble_replies = 1
    assert galvo.identify().startswith("FLUXGALVO")  # one garbled reply: retried
    sim.garble_replies = -1
    with pytest.raises(DeviceError, match="checksum mismatch") as info:
        galvo.identify()
    assert "\n" not in str(info.value)
    sim.garble_replies = 0


def test_injected_error_reply(rig) -> None:
    galvo, sim, *_ = rig
    sim.error_replies = 1
    with pytest.raises(DeviceError, match="ERR 5 injected fault"):
        galvo.position()
    assert galvo.position() == (0.0, 0.0)


def test_garbled_request_is_refused_by_the_device(rig) -> None:
    galvo, sim, *_ = rig
    link = galvo._serial
    link.write(b"POS?*00\n")
    assert link.read_until(b"\n") == b"ERR 1 checksum mismatch*5D\n"
