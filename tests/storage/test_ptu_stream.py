"""``storage.ptu.iter_ptu``: the PTU file of :func:`write_ptu`, produced chunk by chunk
(the daemon streams tick exports with it)."""

from __future__ import annotations

import numpy as np
import pytest

from fluxprobe.errors import StreamError
from fluxprobe.storage import read_ptu, write_ptu
from fluxprobe.storage.ptu import iter_ptu
from fluxprobe.storage.tttr_records import PICOHARP_T2_WRAP


def _header_len(data: bytes) -> int:
    return data.index(b"Header_End") + 48  # tag ident (32) + index, type, value (16)


@pytest.mark.parametrize("cuts", [[], [1], [7, 7, 500, 20_000], list(range(0, 30_000, 977))])
def test_streamed_file_equals_write_ptu_whatever_the_chunks(tmp_path, cuts):
    rng = np.random.default_rng(len(cuts))
    n = 30_000  # over ~6 wraps of the 28-bit time tag: overflow records in between
    ticks = np.sort(rng.integers(0, 6 * PICOHARP_T2_WRAP, n)).astype(np.int64)
    chans = rng.integers(0, 5, n)
    ref = write_ptu(tmp_path / "ref.ptu", ticks, 4e-12, channels=chans, comment="c")
    bounds = [0, *cuts, n]
    chunks = [(ticks[a:b], chans[a:b]) for a, b in zip(bounds[:-1], bounds[1:])]
    data = b"".join(iter_ptu(chunks, 4e-12, n_photons=n, last_tick=int(ticks[-1]), comment="c"))
    want = ref.read_bytes()
    assert len(data) == len(want) and _header_len(data) == _header_len(want)
    assert data[_header_len(data) :] == want[_header_len(want) :]  # the records, exactly
    out = tmp_path / "streamed.ptu"
    out.write_bytes(data)
    back = read_ptu(out)
    assert np.array_equal(back.ticks, ticks) and np.array_equal(back.channels, chans)


def test_a_stream_that_breaks_its_announcement_raises(tmp_path):
    t = np.array([5, 9, 12], np.int64)
    c = np.zeros(3, np.int64)
    with pytest.raises(StreamError):
        b"".join(iter_ptu([(t, c)], 4e-12, n_photons=4, last_tick=12))
    with pytest.raises(StreamError):
        b"".join(iter_ptu([(t[1:], c[1:]), (t[:1], c[:1])], 4e-12, n_photons=3, last_tick=12))
    empty = b"".join(iter_ptu([], 4e-12, n_photons=0, last_tick=0))
    (tmp_path / "e.ptu").write_bytes(empty)
    assert read_ptu(tmp_path / "e.ptu").ticks.size == 0
