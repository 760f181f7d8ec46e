"""Store creation is atomic: a reader racing a writer's creation sees no store or a whole
one, never root metadata without the format attributes (the TCSPC route's 500 of commit
38f73f7) or without its arrays."""

from __future__ import annotations

import threading

import pytest

from fluxprobe.errors import StorageError
from fluxprobe.storage import AcquisitionWriter, ScanWriter, open_acquisition, open_scan

N_STORES = 10


def _race(paths, create, open_store) -> tuple[int, list[str]]:
    """Create ``paths`` one after another while a thread opens the one being created.

    Returns how many opens found a store, and the errors of those that found a half one.
    """
    current = [0]
    stop = threading.Event()
    opened, errors = [0], []

    def reader() -> None:
        while not stop.is_set():
            p = paths[min(current[0], len(paths) - 1)]
            if not p.exists():
                continue
            try:
                r = open_store(p)
                assert not r.complete  # whole: its format attributes and arrays are there
                opened[0] += 1
            except StorageError as exc:
                errors.append(str(exc))

    t = threading.Thread(target=reader, daemon=True)
    t.start()
    try:
        writers = []
        for i, p in enumerate(paths):
            current[0] = i
            writers.append(create(p))
        for w in writers:
            w.close(complete=False)
    finally:
        stop.set()
        t.join(10)
    return opened[0], errors


@pytest.mark.parametrize("kind", ["acquisition", "scan"])
def test_a_reader_racing_the_creation_sees_no_store_or_a_whole_one(tmp_path, kind):
    paths = [tmp_path / f"s{i}.zarr" for i in range(N_STORES)]
    if kind == "acquisition":

        def create(p):
            return AcquisitionWriter(p, 4e-12, flush_interval_s=60, durable=False)

        opener = open_acquisition
    else:

        def create(p):
            return ScanWriter(p, 4, 4, 4e-12, 1e-3, flush_interval_s=60, durable=False)

        opener = open_scan
    opened, errors = _race(paths, create, opener)
    assert errors == [], f"{len(errors)} half-made stores seen, first: {errors[0]}"
    assert opened > 0  # the reader did race the writers
    # nothing of the temporary build directories is left beside the stores
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in paths)


def test_an_existing_store_is_refused_and_overwrite_replaces_it(tmp_path):
    p = tmp_path / "a.zarr"
    w = AcquisitionWriter(p, 4e-12, durable=False)
    w.append([1, 2, 3])
    w.close()
    with pytest.raises(StorageError, match="already exists"):
        AcquisitionWriter(p, 4e-12, durable=False)
    assert open_acquisition(p).n_records == 3
    w = AcquisitionWriter(p, 4e-12, durable=False, overwrite=True)
    w.append([5])
    w.close()
    r = open_acquisition(p)
    assert r.n_records == 1 and r.complete
    assert [q.name for q in tmp_path.iterdir()] == ["a.zarr"]
    assert not (p / ".fluxprobe-writer.lock").exists()  # the lock moved with the store
