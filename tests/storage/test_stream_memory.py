"""A stream much longer than the chunk setting probes in memory that does not grow with it.

Each probe runs in its own process (the pipeline the command line and the daemon call:
open the input, :func:`run_probe`); its peak resident set is the kernel's ``ru_maxrss`` of
that child (``os.wait4``), which counts the pages of a memory-mapped file it touched as
well as its heap.  The streams — 5·10⁵ and 3·10⁶ photons of a flat flux with a tone, as a
memory-mapped ``.npy`` and as an acquisition store — are written chunk by chunk, and probed
with a chunk setting of 2^16 photons: the larger ones are 46 chunks.  Held whole, the
3·10⁶-photon stream would add its 24 MB of ticks and the probe's per-photon work arrays
(~144 bytes per photon before chunking: 430 MB); chunked, the peaks differ by less than
the work arrays of one chunk.
"""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from fluxprobe.storage.acquisition import AcquisitionWriter

Q = 4e-12
RATE = 1e6
CHUNK = 1 << 16
#: peak-RSS difference allowed between the small and the large stream (bytes): well under
#: the 24 MB of the large stream's ticks alone
GROWTH = 16e6
PROBE = """
import json, sys
from fluxprobe.probing.pipeline import ProbeRequest, run_probe
from fluxprobe.storage.inputs import open_input, open_npy
path, w = sys.argv[1], sys.argv[2]
if path.endswith(".npy"):
    s = open_npy(path, 4e-12, w, chunk_photons=CHUNK)
else:
    s = open_input(path, chunk_photons=CHUNK)
assert s.chunked or s.n <= CHUNK
r = run_probe(s, ProbeRequest.build(bands=["0:40"]))
print(json.dumps({"n": r["n_timestamps"], "dc": r["dc"],
                  "f": [c["frequency"] for c in r["components"] if c["kind"] == "line"]}))
""".replace("CHUNK", str(CHUNK))


def _chunks(n, seed):
    """Sorted ticks of n photons (flat 1 Mcps, a 0.4 modulation at 7 Hz), 2^18 at a time."""
    rng = np.random.default_rng(seed)
    peak = 1.4 * RATE
    last, left = 0, n
    while left:
        m = int(min(1 << 18, left) * 1.5) + 64
        t = last + np.cumsum(np.floor(rng.exponential(1 / (peak * Q), m)).astype(np.int64) + 1)
        keep = rng.random(m) * peak < RATE * (1 + 0.4 * np.cos(2 * np.pi * 7.0 * t * Q))
        t = t[keep][:left]
        last, left = int(t[-1]), left - t.size
        yield t


def _write_npy(path, n, seed):
    with open(path, "wb") as fh:
        np.lib.format.write_array_header_1_0(
            fh, {"descr": "<i8", "fortran_order": False, "shape": (n,)}
        )
        for t in _chunks(n, seed):
            fh.write(t.tobytes())
            last = int(t[-1])
    return str((last + 1) * 4 / 10**12 * 1.000001)


def _write_store(path, n, seed):
    w = AcquisitionWriter(path, Q, chunk_records=1 << 15, durable=False, flush_interval_s=3600)
    with w:
        for t in _chunks(n, seed):
            w.append(t, np.ones(t.size, np.uint8))
            w.flush()
    return "0"


def _probe(path, w):
    proc = subprocess.Popen(
        [sys.executable, "-c", PROBE, str(path), w],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    _, status, usage = os.wait4(proc.pid, 0)
    out, err = proc.stdout.read(), proc.stderr.read()
    assert os.waitstatus_to_exitcode(status) == 0, err.decode()[-3000:]
    return json.loads(out), usage.ru_maxrss * 1024


def test_peak_memory_does_not_grow_with_the_photon_count(tmp_path):
    small, large, store = tmp_path / "s.npy", tmp_path / "l.npy", tmp_path / "l.zarr"
    w_s = _write_npy(small, 500_000, 1)
    w_l = _write_npy(large, 3_000_000, 2)
    _write_store(store, 3_000_000, 2)
    r_s, rss_s = _probe(small, w_s)
    r_l, rss_l = _probe(large, w_l)
    r_z, rss_z = _probe(store, "")
    assert (r_s["n"], r_l["n"], r_z["n"]) == (500_000, 3_000_000, 3_000_000)
    for r in (r_s, r_l, r_z):  # the 7 Hz line is found in every stream
        assert any(abs(f - 7.0) < 0.01 for f in r["f"]), r
    assert r_z["f"] == pytest.approx(r_l["f"], abs=1e-3)  # same photons, same lines
    assert rss_l - rss_s < GROWTH, (rss_s, rss_l)
    assert rss_z - rss_s < GROWTH + 16e6, (rss_s, rss_z)  # zarr's decompression buffers
