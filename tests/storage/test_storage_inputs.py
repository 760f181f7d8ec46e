"""open_any / open_input: every kind of input, and one-line errors for everything else."""

from __future__ import annotations

import numpy as np
import pytest
import zarr

from fluxprobe.errors import InputError, StorageError
from fluxprobe.probing.stream import Stream
from fluxprobe.storage import (
    AcquisitionReader,
    AcquisitionWriter,
    Results,
    ScanReader,
    ScanWriter,
    open_any,
    open_input,
    write_ptu,
    write_results,
)


@pytest.fixture
def stores(tmp_path):
    acq = tmp_path / "acq.zarr"
    with AcquisitionWriter(acq, 4e-12) as w:
        w.append([1, 5, 9, 12], [0, 1, 0, 1])
    scan = tmp_path / "scan.zarr"
    with ScanWriter(scan, 2, 1, 4e-12, 1e-9) as w:
        w.write_pixel(0, [3, 4])
        w.write_pixel(1, [7])
    res = tmp_path / "res.zarr"
    write_results(res, [{"dc": 1.0}], {"engine": "x"})
    ptu = write_ptu(tmp_path / "f.ptu", [2, 4, 6], channels=[0, 1, 1])
    return {"acq": acq, "scan": scan, "res": res, "ptu": ptu}


def test_open_any_detects_the_kind(stores):
    assert isinstance(open_any(stores["acq"]), AcquisitionReader)
    assert isinstance(open_any(stores["scan"]), ScanReader)
    assert isinstance(open_any(stores["res"]), Results)


def test_open_input_gives_streams(stores):
    s = open_input(stores["acq"], channel=1)
    assert isinstance(s, Stream) and s.ticks.tolist() == [5, 12]
    assert open_input(stores["scan"], pixel=1).ticks.tolist() == [7]
    s = open_input(stores["ptu"], channel=1)
    assert s.ticks.tolist() == [4, 6] and s.resolution_s == 4e-12
    assert open_input(str(stores["ptu"])).n == 3


def test_open_input_refuses_with_one_line(stores, tmp_path):
    npy = tmp_path / "x.npy"
    np.save(npy, np.arange(3))
    zarr.create_group(str(tmp_path / "plain.zarr"), attributes={"hello": 1})
    (tmp_path / "empty").mkdir()
    cases = [
        (dict(path=stores["scan"]), InputError, "pixel=<index>"),
        (dict(path=stores["scan"], pixel=0, channel=1), InputError, "channel"),
        (dict(path=stores["scan"], pixel=9), InputError, "outside"),
        (dict(path=stores["acq"], pixel=0), InputError, "no pixels"),
        (dict(path=stores["res"]), InputError, "results store"),
        (dict(path=stores["ptu"], pixel=0), InputError, "pixel selection"),
        (dict(path=npy), StorageError, "unsupported input"),
        (dict(path=tmp_path / "missing.ptu"), StorageError, "no such file"),
        (dict(path=tmp_path / "missing.zarr"), StorageError, "no such file"),
        (dict(path=tmp_path / "plain.zarr"), StorageError, "not a fluxprobe store"),
        (dict(path=tmp_path / "empty"), StorageError, "not a Zarr v3 store"),
    ]
    for kw, err, text in cases:
        path = kw.pop("path")
        with pytest.raises(err) as exc:
            open_input(path, **kw)
        msg = str(exc.value)
        assert text in msg and str(path) in msg and "\n" not in msg, (path, kw, msg)
    with pytest.raises(StorageError, match="not a fluxprobe store"):
        open_any(tmp_path / "plain.zarr")


def test_storage_does_not_import_upper_layers():
    import subprocess
    import sys

    code = (
        "import sys, fluxprobe.storage; bad = [m for m in sys.modules if "
        "m.split('.')[:2] in (['fluxprobe', 'server'], ['fluxprobe', 'client'], "
        "['fluxprobe', 'drivers'], ['fluxprobe', 'lab'])]; print(bad)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=True,
        cwd=__import__("storage_helpers").REPO,
    )
    assert out.stdout.strip() == "[]"
