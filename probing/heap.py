"""Keep finufft's per-transform fine grid in the heap while a scan runs (glibc only).

finufft 2.5 allocates its fine grid (σ^d·B complex values: 105 MB for a float32 2^23
sub-band as 1024 × 8192, 270 MB for a double 2^23 one at σ = 2) at every ``execute`` and
frees it at the end.  glibc serves blocks above its mmap threshold (≤ 32 MiB) with a
fresh ``mmap`` each time, so every transform pays the kernel's page faults and zeroing of
the whole grid again: measured 0.10 s of a 0.55 s float32 transform (M = 940k, 2-core VM).

:func:`heap_reuse` turns glibc's mmap use off (``M_MMAP_MAX = 0``) and raises its trim
threshold for as long as any scan in the process is inside it (a counter, so concurrent
and nested scans share one setting); the grid then comes from the heap and the next
transform reuses the same pages.  When the last scan leaves, the defaults are put back
(``M_MMAP_MAX = 65536``, ``M_TRIM_THRESHOLD = 128 KiB``; glibc's dynamic threshold stays
off from the first call on, which only means that large blocks are mmapped at the
threshold glibc had reached) and ``malloc_trim(0)`` returns the freed pages to the system.
Elsewhere (not glibc, or ``FLUXPROBE_HEAP_REUSE=0``) it does nothing.

Only the float32 detection tier uses it (``NufftSettings(precision="float32")``, the default,
on bands where the tier runs, :func:`probing.nufft32.tier_pays`):
it trades memory for time.  Measured on 338 sub-bands of E.2.2 (2 worker threads, 2-core
VM, one run each): 57.6 s and 62.8 s wall, 2.1–4.9 M page faults, peak RSS 1.9–2.6 GB,
against 68.5 s, 9.5 M faults and 0.8 GB without it; before :func:`release` trimmed, the
whole E.2.2 run (6760 sub-bands) peaked at 9.9 GB.  The double engine keeps glibc's
behaviour and its memory.

Threads.  glibc gives each new thread its own arena, and a thread arena serves any block
above 64 MiB by ``mmap`` whatever ``M_MMAP_MAX`` says, so :func:`heap_reuse` alone helps
only chunks that run on the main thread.  :func:`share_main_arena` (``M_ARENA_MAX = 1``)
makes threads created afterwards use the main arena; the CLI calls it first thing, before
it starts any thread.  Measured on the E.2.2 slice (16 float32 sub-bands of 2^23, M = 940k,
2 worker threads, 2-core VM): 0.50 M page faults and 2.0–2.4 s of system time a run
without it, 0.07–0.16 M and 0.5–1.0 s with it.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
import threading
from collections.abc import Iterator
from typing import Literal

__all__ = ["heap_reuse", "active", "share_main_arena", "release", "trim"]

_M_TRIM_THRESHOLD = -1
_M_MMAP_MAX = -4
_M_ARENA_MAX = -8
_DEFAULT_MMAP_MAX = 65536
_DEFAULT_TRIM = 128 * 1024
_TRIM_DURING = 2**31 - 1

_lock = threading.Lock()
_depth = 0
_libc: ctypes.CDLL | Literal[False] | None = None  # None: not looked up yet; False: unavailable


def _glibc() -> ctypes.CDLL | Literal[False]:
    global _libc
    if _libc is None:
        _libc = False
        if sys.platform.startswith("linux") and os.environ.get("FLUXPROBE_HEAP_REUSE") != "0":
            try:
                lib = ctypes.CDLL("libc.so.6")
                getattr(lib, "gnu_get_libc_version")  # noqa: B009  (glibc, not musl)
                lib.mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
                lib.malloc_trim.argtypes = [ctypes.c_size_t]
                _libc = lib
            except (OSError, AttributeError):
                _libc = False
    return _libc or False


def share_main_arena() -> bool:
    """Threads created from now on allocate from the main arena (glibc); True if set."""
    lib = _glibc()
    return lib is not False and bool(lib.mallopt(_M_ARENA_MAX, 1))


class _Mallinfo2(ctypes.Structure):
    _fields_ = [
        (name, ctypes.c_size_t)
        for name in (
            "arena",
            "ordblks",
            "smblks",
            "hblks",
            "hblkhd",
            "usmblks",
            "fsmblks",
            "uordblks",
            "fordblks",
            "keepcost",
        )
    ]


#: Free bytes held in the heap above which :func:`release` trims it.
TRIM_FREE_BYTES = 512 << 20


def free_bytes() -> int | None:
    """Free bytes glibc holds in its arenas (``mallinfo2().fordblks``); None elsewhere."""
    lib = _glibc()
    fn = getattr(lib, "mallinfo2", None) if lib else None
    if fn is None:
        return None
    fn.restype = _Mallinfo2
    return int(fn().fordblks)


def release() -> bool:
    """Inside :func:`heap_reuse`: give the heap's free pages back (``malloc_trim(0)``) once
    it holds more than :data:`TRIM_FREE_BYTES` of them; True if it trimmed.

    Called after every chunk of a scan.  With mmap off, two threads' allocations of
    different sizes fragment the heap (a chunk's 15 MB arrays carved out of a freed 105 MB
    grid send the next grid to fresh memory) and nothing goes back until the scan ends:
    the 6760 sub-bands of E.2.2 grew to 9.9 GB RSS (0.8 GB without reuse), ~1.3 MB a
    sub-band.  Trimming at 512 MiB free bounds RSS to the live set plus that, at the cost
    of faulting the trimmed pages in again once every few hundred sub-bands; trimming after
    every chunk instead faulted 13k pages a sub-band (no reuse: 28k)."""
    lib = _glibc()
    if not lib or _depth == 0:
        return False
    free = free_bytes()
    if free is not None and free <= TRIM_FREE_BYTES:
        return False
    lib.malloc_trim(0)
    return True


def trim() -> bool:
    """``malloc_trim(0)`` now (glibc only): a pass over a chunked stream gives its chunks'
    freed work arrays back, so that its peak stays that of the chunks it holds."""
    lib = _glibc()
    if not lib:
        return False
    lib.malloc_trim(0)
    return True


def active() -> bool:
    """Whether a :func:`heap_reuse` block is in force in this process."""
    return _depth > 0 and bool(_glibc())


@contextlib.contextmanager
def heap_reuse() -> Iterator[None]:
    """Within the block, large allocations come from (and return to) the heap."""
    global _depth
    lib = _glibc()
    if not lib:
        yield
        return
    with _lock:
        if _depth == 0:
            lib.mallopt(_M_MMAP_MAX, 0)
            lib.mallopt(_M_TRIM_THRESHOLD, _TRIM_DURING)
        _depth += 1
    try:
        yield
    finally:
        with _lock:
            _depth -= 1
            if _depth == 0:
                lib.mallopt(_M_MMAP_MAX, _DEFAULT_MMAP_MAX)
                lib.mallopt(_M_TRIM_THRESHOLD, _DEFAULT_TRIM)
                lib.malloc_trim(0)
