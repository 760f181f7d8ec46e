"""Child process for the storage tests: writes a store continuously, reporting commits.

Usage: ``writer_proc.py acquisition PATH N_TOTAL BLOCK CHUNK [resume]`` or
``writer_proc.py scan PATH NX NY``; after every explicit flush it prints ``committed <n>``
(flushed), so the parent knows what must survive a SIGKILL.  ``writer_proc.py scanrace
PATH NX NY`` flushes every pixel as soon as it is written (ticks from
:func:`storage_helpers.race_pixel_ticks`), for readers racing it.
"""

from __future__ import annotations

import sys

import numpy as np
from storage_helpers import race_pixel_markers, race_pixel_ticks

from fluxprobe.storage import AcquisitionWriter, ScanWriter


def acquisition(path: str, n_total: int, block: int, chunk: int, resume: bool) -> None:
    if resume:
        w = AcquisitionWriter.resume(path, flush_interval_s=0.05)
    else:
        w = AcquisitionWriter(
            path,
            4e-12,
            metadata={"device": {"model": "child"}},
            flush_interval_s=0.05,
            chunk_records=chunk,
            marker_chunk_records=64,
        )
    print("started", flush=True)
    k = 0
    while n_total < 0 or w.n_records < n_total:
        a = w.n_records
        b = a + block if n_total < 0 else min(a + block, n_total)
        i = np.arange(a, b, dtype=np.int64)
        w.append(5 * i + (i % 3), (i % 2).astype(np.uint8))
        if k % 10 == 0:
            w.append_markers([5 * a], [1])
        k += 1
        if k % 3 == 0:
            w.flush()
            print(f"committed {w.n_committed}", flush=True)
    w.close()
    print(f"closed {w.n_committed}", flush=True)


def _scan_writer(path: str, nx: int, ny: int, **kw) -> ScanWriter:
    """A scan store at 4 ps ticks and 1 µs dwell."""
    return ScanWriter(path, nx, ny, 4e-12, 1e-6, **kw)


def scan(path: str, nx: int, ny: int) -> None:
    w = _scan_writer(
        path,
        nx,
        ny,
        pattern="serpentine",
        x_range=(0, 1),
        y_range=(0, 1),
        flush_interval_s=0.05,
        chunk_records=256,
        pixel_chunk=16,
    )
    print("started", flush=True)
    for i in range(nx * ny):
        w.write_pixel(i, np.arange(i % 50, dtype=np.int64) * 1000 + i)
        if i % 5 == 4:
            w.flush()
            print(f"committed {w.pixels_done}", flush=True)
    w.close()
    print("closed", flush=True)


def scan_race(path: str, nx: int, ny: int) -> None:
    """Write every pixel and flush it at once, as fast as possible (small chunks, so that
    chunks are rewritten and the ticks array grows while readers look)."""
    w = _scan_writer(
        path,
        nx,
        ny,
        flush_interval_s=10.0,
        chunk_records=64,
        pixel_chunk=8,
        durable=False,
    )
    print("started", flush=True)
    for i in range(nx * ny):
        mt, mc = race_pixel_markers(i)
        w.write_pixel(i, race_pixel_ticks(i), marker_ticks=mt, marker_channels=mc, start_tick=i)
        w.flush()
    w.close()
    print("closed", flush=True)


if __name__ == "__main__":
    kind, path = sys.argv[1], sys.argv[2]
    if kind == "acquisition":
        acquisition(
            path,
            int(sys.argv[3]),
            int(sys.argv[4]),
            int(sys.argv[5]),
            len(sys.argv) > 6 and sys.argv[6] == "resume",
        )
    elif kind == "scanrace":
        scan_race(path, int(sys.argv[3]), int(sys.argv[4]))
    else:
        scan(path, int(sys.argv[3]), int(sys.argv[4]))
