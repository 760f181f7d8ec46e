"""MicroPython's tick clock for the firmware under CPython (tests only).

``ticks_us`` wraps at 2**30 as on the RP2040 port, so firmware that subtracts ticks
instead of calling ``ticks_diff`` fails here too.  The clock is virtual (``advance``;
``sleep_us`` advances it) or real (``use_real``: monotonic time, for a firmware thread
serving a real host over a pty).
"""

import time

TICKS_PERIOD = 1 << 30
_HALF = TICKS_PERIOD // 2

_virtual_us = [TICKS_PERIOD - 5_000]  # five milliseconds before the first wrap
_real = [False]


def use_virtual(start_us: int = TICKS_PERIOD - 5_000) -> None:
    _real[0] = False
    _virtual_us[0] = int(start_us)


def use_real() -> None:
    _real[0] = True


def now_us() -> int:
    """The unwrapped clock (tests read it to date events)."""
    if _real[0]:
        return time.monotonic_ns() // 1000
    return _virtual_us[0]


def advance(us: int) -> None:
    if _real[0]:
        raise RuntimeError("the real clock cannot be advanced")
    _virtual_us[0] += int(us)


def ticks_us() -> int:
    return now_us() % TICKS_PERIOD


def ticks_diff(a: int, b: int) -> int:
    return ((a - b + _HALF) % TICKS_PERIOD) - _HALF


def ticks_add(a: int, delta: int) -> int:
    return (a + delta) % TICKS_PERIOD


def sleep_us(us: int) -> None:
    if _real[0]:
        time.sleep(us / 1e6)
    else:
        advance(us)
