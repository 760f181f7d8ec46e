"""The galvo firmware (``drivers/firmware``) under CPython, with its pins stubbed.

:func:`load_firmware` imports the shipped ``main.py`` and ``galvo_hw.py`` as a Pico
would run them, with the pin-level ``machine`` and ``utime`` stubs of
``tests/drivers/micropython`` in place, and returns a :class:`Firmware`: the controller,
its board, the pin log, and a model of the DAC8552 that decodes the SPI bytes between
SYNC edges.  :func:`serve_on_pty` runs the firmware's own main loop on a pty, so the
host driver (pyserial) talks to it as to a board on a USB-serial cable.
"""

from __future__ import annotations

import importlib.util
import os
import sys
import threading
import tty
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

import fluxprobe.drivers

FIRMWARE_DIR = Path(fluxprobe.drivers.__file__).parent / "firmware"
STUBS = Path(__file__).parent / "micropython"


def _load(name: str, path: Path) -> ModuleType:
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


class Dac8552:
    """The DAC8552 as its pins see it: 24 bits clocked in while SYNC is low form a frame
    (control byte, 16 data bits); bit 2 selects buffer A/B, bit 4 loads DAC A from
    buffer A, bit 5 loads DAC B from buffer B.  A frame cut short by SYNC is ignored, as
    the datasheet says."""

    def __init__(self, sync_pin: int, spi_id: int) -> None:
        self.sync_pin, self.spi_id = sync_pin, spi_id

    def outputs(self, log) -> list[tuple[int, int, int]]:
        """(t_us, code A, code B) after every frame that loaded an output."""
        buffers, dac, out = [0, 0], [None, None], []
        sync, frame_bytes = 1, bytearray()
        for ev in log:
            if ev[0] == "edge" and ev[2] == self.sync_pin:
                if sync == 1 and ev[3] == 0:
                    frame_bytes = bytearray()
                elif sync == 0 and ev[3] == 1 and len(frame_bytes) == 3:
                    ctrl, data = frame_bytes[0], frame_bytes[1] << 8 | frame_bytes[2]
                    assert ctrl & 0xC3 == 0, f"control byte {ctrl:#04x}: reserved/power-down"
                    buffers[(ctrl >> 2) & 1] = data
                    loaded = False
                    for ch, bit in ((0, 0x10), (1, 0x20)):
                        if ctrl & bit:
                            dac[ch] = buffers[ch]
                            loaded = True
                    if loaded:
                        out.append((ev[1], dac[0], dac[1]))
                sync = ev[3]
            elif ev[0] == "spi" and ev[2] == self.spi_id and sync == 0:
                frame_bytes += ev[3]
        return out


@dataclass
class Firmware:
    main: ModuleType
    hw: ModuleType
    machine: ModuleType
    utime: ModuleType
    board: object
    controller: object
    dac: Dac8552

    @property
    def bus(self):
        return self.machine.BUS

    def dac_outputs(self):
        return self.dac.outputs(self.bus.log)

    def marker_pulses(self) -> list[tuple[int, int]]:
        """(t_us, bits) of every rising edge on the marker pins: bit 1 pixel, bit 2 line;
        edges of both pins at the same instant are one pulse with both bits."""
        pins = {self.hw.PIXEL_MARKER_PIN: 1, self.hw.LINE_MARKER_PIN: 2}
        pulses: list[list[int]] = []
        for ev in self.bus.log:
            if ev[0] == "edge" and ev[2] in pins and ev[3] == 1:
                if pulses and pulses[-1][0] == ev[1]:
                    pulses[-1][1] |= pins[ev[2]]
                else:
                    pulses.append([ev[1], pins[ev[2]]])
        return [(t, b) for t, b in pulses]

    def request(self, line: bytes) -> bytes:
        return self.controller.handle(line)


@contextmanager
def load_firmware(*, real_clock: bool = False, **controller_kw) -> Iterator[Firmware]:
    """The shipped firmware, imported afresh with the stubs (see the module docstring)."""
    names = ("machine", "utime", "galvo_hw")
    saved = {n: sys.modules.get(n) for n in names}
    try:
        utime = _load("utime", STUBS / "utime.py")
        machine = _load("machine", STUBS / "machine.py")
        if real_clock:
            utime.use_real()
        hw = _load("galvo_hw", FIRMWARE_DIR / "galvo_hw.py")
        main = _load("fluxgalvo_main", FIRMWARE_DIR / "main.py")
        board = hw.Board()
        controller = main.Controller(board, **controller_kw)
        yield Firmware(
            main, hw, machine, utime, board, controller, Dac8552(hw.DAC_SYNC_PIN, hw.SPI_ID)
        )
    finally:
        sys.modules.pop("fluxgalvo_main", None)
        for n, m in saved.items():
            if m is None:
                sys.modules.pop(n, None)
            else:
                sys.modules[n] = m


@contextmanager
def serve_on_pty(fw: Firmware) -> Iterator[str]:
    """Run ``fw``'s main loop (``Controller.run``) on the master side of a pty; yields
    the slave's name for pyserial.  Needs ``load_firmware(real_clock=True)``."""
    master, slave = os.openpty()
    tty.setraw(slave)
    fw.board.link.attach(master)
    stop = threading.Event()
    errors: list[BaseException] = []

    def loop() -> None:
        try:
            fw.controller.run(
                fw.board.link, keep_running=lambda: not stop.is_set(), idle=lambda: stop.wait(2e-4)
            )
        except BaseException as exc:  # reported by the test, not lost in the thread
            errors.append(exc)

    thread = threading.Thread(target=loop, name="firmware", daemon=True)
    thread.start()
    try:
        yield os.ttyname(slave)
    finally:
        stop.set()
        thread.join(2.0)
        os.close(master)
        os.close(slave)
    if errors:
        raise errors[0]
