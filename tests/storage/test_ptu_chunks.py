"""PicoQuant files read chunk by chunk (storage/ptu_chunks.py) are the files read whole.

Ground truth: :func:`storage.ptu.read_ptu` on the same file (tested against ptufile in
tests/probing/test_real_files.py): the same ticks in the same order, the same exposure and
its source, the same channels, for every real file and for a T2 file written with
overflow records; chunk settings from 16 photons up, so that blocks of records end
anywhere (inside overflow runs included).
"""

from pathlib import Path

import numpy as np
import pytest

from fluxprobe.errors import StreamError
from fluxprobe.storage.ptu import read_ptu, write_ptu
from fluxprobe.storage.ptu_chunks import PtuTickSource, ptu_stream

REAL = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "real"
FILES = [
    "hydraharp_v10_t3.ptu",
    "hydraharp_v20_t3.ptu",
    "microtime200_hh400_beads_t3_image.ptu",
    "picoharp300_single_emitter_trace1.pt3",
]


def _all(s):
    return np.concatenate([t for _, t in s.chunks()])


def _same(path, channel, chunk):
    ref = read_ptu(path).to_stream(channel)
    s = ptu_stream(path, channel, chunk_photons=chunk)
    assert isinstance(s.source, PtuTickSource) and s.chunked == (s.n > chunk)
    assert s.n == ref.n
    assert np.array_equal(_all(s), ref.ticks)
    assert s.exposure_ticks == ref.exposure_ticks
    assert s.exposure_source == ref.exposure_source
    assert s.channels_present() == ref.channels_present()


@pytest.mark.parametrize("name", FILES)
@pytest.mark.parametrize("chunk", [16, 1000, 65_537])
def test_real_files_read_in_chunks_are_the_files_read_whole(name, chunk):
    path = REAL / name
    if not path.is_file():
        pytest.skip(f"real data file {path} not present")
    if read_ptu(path).ticks.size <= chunk:
        pytest.skip("fewer photons than the chunk")
    _same(path, None, chunk)
    present = read_ptu(path).to_stream().channels_present()
    _same(path, present[-1], chunk)


def test_a_t2_file_with_overflows_reads_the_same_in_chunks(tmp_path):
    rng = np.random.default_rng(2)
    ticks = np.sort(rng.integers(0, 40 * 210698240, 5000))  # ~40 wraps of the T2 clock
    ch = rng.integers(1, 3, ticks.size)
    path = write_ptu(tmp_path / "t.ptu", ticks, 4e-12, channels=ch)
    for chunk in (16, 333, 4096):
        _same(path, None, chunk)
        _same(path, 2, chunk)
    with pytest.raises(StreamError, match="no photons on channel 4"):
        ptu_stream(path, 4, chunk_photons=16)
