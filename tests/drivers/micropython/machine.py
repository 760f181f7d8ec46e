"""A pin-level stand-in for MicroPython's ``machine`` module (firmware tests under CPython).

Nothing here knows the firmware: it offers ``Pin``, ``SPI``, ``UART`` and ``mem32`` as
MicroPython's rp2 port does, and records what the pins do on one shared :data:`BUS`:
every level change of every pin (``("edge", t_us, pin, level)``, including the RP2040
SIO set/clear registers written through ``mem32``) and every byte clocked out of an SPI
bus (``("spi", t_us, spi_id, bytes)``), in order, dated by the ``utime`` stub's clock.
A DAC model in the tests reads that log as a DAC8552 would see its pins.

``BUS.on_rise``, if set, is called with the set of pins that went high in one write (a
cable to another device: the tests wire the marker pins to a simulated TDC's inputs).

``UART`` keeps received bytes in a buffer (``feed``) and what the firmware sends in
``sent``, or talks to a file descriptor (``attach(fd)``: a pty master).
"""

from __future__ import annotations

import os
import select

import utime

SIO_BASE = 0xD0000000
GPIO_OUT_SET = SIO_BASE + 0x014
GPIO_OUT_CLR = SIO_BASE + 0x018


class Bus:
    """Pin levels and the ordered log of edges and SPI bytes."""

    def __init__(self) -> None:
        self.levels: dict[int, int] = {}
        self.modes: dict[int, int] = {}
        self.log: list[tuple] = []
        self.spi_config: dict[int, dict] = {}
        self.on_rise = None

    def set_level(self, pin: int, level: int, t_us: int | None = None) -> bool:
        """Drive ``pin`` (at ``t_us``, default now); True if it rose."""
        level = 1 if level else 0
        if self.levels.get(pin) != level:
            self.levels[pin] = level
            self.log.append(("edge", utime.now_us() if t_us is None else t_us, pin, level))
            return level == 1
        return False

    def rose(self, pins: set[int]) -> None:
        if pins and self.on_rise is not None:
            self.on_rise(pins)

    def edges(self, pin: int) -> list[tuple[int, int]]:
        """(t_us, level) of every change of ``pin``."""
        return [(e[1], e[3]) for e in self.log if e[0] == "edge" and e[2] == pin]


BUS = Bus()


def reset() -> None:
    """Forget every pin and every log entry (a fresh board)."""
    global BUS
    BUS.__init__()


class Pin:
    IN = 0
    OUT = 1
    PULL_UP = 1
    PULL_DOWN = 2

    def __init__(self, id: int, mode: int = -1, pull: int | None = None, *, value=None):
        self.id = int(id)
        if mode != -1:
            BUS.modes[self.id] = mode
        if value is not None:
            BUS.set_level(self.id, value)

    def value(self, v=None):
        if v is None:
            return BUS.levels.get(self.id, 0)
        if BUS.modes.get(self.id) != Pin.OUT:
            raise OSError(f"pin {self.id} is not an output")
        if BUS.set_level(self.id, v):
            BUS.rose({self.id})
        return None

    def on(self) -> None:
        self.value(1)

    def off(self) -> None:
        self.value(0)

    high, low = on, off


class SPI:
    MSB = 0
    LSB = 1

    def __init__(self, id: int, baudrate: int = 1_000_000, *, polarity: int = 0,
                 phase: int = 0, bits: int = 8, firstbit: int = MSB, sck=None, mosi=None,
                 miso=None) -> None:  # fmt: skip
        self.id = int(id)
        BUS.spi_config[self.id] = {
            "baudrate": baudrate,
            "polarity": polarity,
            "phase": phase,
            "bits": bits,
            "firstbit": firstbit,
            "sck": None if sck is None else sck.id,
            "mosi": None if mosi is None else mosi.id,
        }

    def write(self, buf) -> None:
        BUS.log.append(("spi", utime.now_us(), self.id, bytes(buf)))


class _Mem32:
    """The RP2040 SIO output set/clear registers; any other address is refused."""

    def __setitem__(self, addr: int, value: int) -> None:
        if addr not in (GPIO_OUT_SET, GPIO_OUT_CLR):
            raise ValueError(f"mem32 stub: address {addr:#x} not modelled")
        level = 1 if addr == GPIO_OUT_SET else 0
        now = utime.now_us()  # one register write: every pin changes at the same instant
        rose = set()
        for pin in range(30):
            if value >> pin & 1:
                if BUS.modes.get(pin) != Pin.OUT:
                    raise OSError(f"pin {pin} is not an output")
                if BUS.set_level(pin, level, now):
                    rose.add(pin)
        BUS.rose(rose)


mem32 = _Mem32()


class UART:
    def __init__(self, id: int, baudrate: int = 115200, *, bits: int = 8, parity=None,
                 stop: int = 1, tx=None, rx=None, timeout: int = 0, **kw) -> None:  # fmt: skip
        self.id = int(id)
        self.config = {"baudrate": baudrate, "bits": bits, "parity": parity, "stop": stop}
        self._rx = bytearray()
        self.sent = bytearray()
        self._fd: int | None = None

    def attach(self, fd: int) -> None:
        """Talk to ``fd`` (e.g. a pty master) from now on."""
        self._fd = fd

    def feed(self, data: bytes) -> None:
        self._rx += data

    def _pull(self) -> None:
        if self._fd is None:
            return
        while select.select([self._fd], [], [], 0)[0]:
            try:
                chunk = os.read(self._fd, 4096)
            except OSError:
                return
            if not chunk:
                return
            self._rx += chunk

    def any(self) -> int:
        self._pull()
        return len(self._rx)

    def read(self, n: int = -1):
        self._pull()
        if not self._rx:
            return None
        n = len(self._rx) if n is None or n < 0 else n
        out = bytes(self._rx[:n])
        del self._rx[:n]
        return out

    def write(self, data) -> int:
        data = bytes(data)
        if self._fd is not None:
            os.write(self._fd, data)
        else:
            self.sent += data
        return len(data)
