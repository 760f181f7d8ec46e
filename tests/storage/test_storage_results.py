"""Results stores: per-pixel result dicts round-trip, provenance, validation, atomicity."""

from __future__ import annotations

import math

import numpy as np
import pytest
import zarr
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fluxprobe.errors import InputError, StorageError
from fluxprobe.storage import read_results, write_results

_BANDS = [{"f_lo": 0.0, "f_hi": 1e9, "name": "low"}, {"f_lo": 1e9, "f_hi": 2e9, "name": "high"}]


def _pixels():
    return [
        {
            "dc": 1.5e5,
            "components": [
                {"frequency": 1.0e6, "amplitude": 2.0e4, "phase": 0.25, "band": 0, "snr": 12.5},
                {"frequency": 1.5e9, "amplitude": 9.0e3, "phase": -3.0, "band": 1, "snr": 4.0},
            ],
            "bands": [
                {**_BANDS[0], "threshold": 3.1, "noise": 10.0, "edges": [0.0, 1e9]},
                {**_BANDS[1], "threshold": 2.9, "noise": None, "edges": [1e9, 2e9]},
            ],
            "n_photons": 15_000,
            "converged": True,
            "engine_note": "ok",
        },
        {
            "dc": 0.0,
            "components": [],
            "bands": [
                {**_BANDS[0], "threshold": 3.0, "noise": 11.0, "edges": [0.0, 1e9]},
                {**_BANDS[1], "threshold": 3.3, "noise": 12.0, "edges": [1e9, 2e9]},
            ],
            "n_photons": 0,
            "converged": False,
            "engine_note": "empty pixel",
        },
    ]


def test_results_round_trip(tmp_path):
    path = tmp_path / "res.zarr"
    prov = {
        "engine": "nufft-banded",
        "parameters": {"eps": 1e-9, "bands": [[0, 1e9]]},
        "input": str(tmp_path / "scan.zarr"),
    }
    write_results(path, _pixels(), prov, nx=2, ny=1, pattern="raster")
    res = read_results(path)
    assert res.to_list() == _pixels()
    assert len(res) == 2 and res[1]["engine_note"] == "empty pixel"
    assert res.provenance["engine"] == "nufft-banded"
    assert res.provenance["parameters"] == prov["parameters"]
    assert "software_version" in res.provenance and res.provenance["created_utc"].endswith("Z")
    assert res.attrs["format"] == "fluxprobe-results" and res.attrs["complete"] is True
    assert res.attrs["nx"] == 2 and res.n_bands == 2
    # columns readable with plain zarr, with units
    g = zarr.open_group(str(path), mode="r")
    assert g["components/frequency"].attrs["units"] == "Hz"
    np.testing.assert_array_equal(g["components/frequency"][:], [1.0e6, 1.5e9])
    np.testing.assert_array_equal(g["component_offsets"][:], [0, 2, 0 + 2])
    assert g["bands/threshold"].shape == (2, 2) and g["bands/edges"].shape == (2, 2, 2)
    assert g["pixels/n_photons"].dtype == np.int64 and g["pixels/converged"].dtype == bool


def test_results_refuse_bad_input(tmp_path):
    p = tmp_path / "r.zarr"
    with pytest.raises(InputError, match="'dc' must be a finite"):
        write_results(p, [{"dc": float("nan"), "components": []}], {})
    with pytest.raises(InputError, match="'frequency' must be"):
        write_results(p, [{"dc": 1.0, "components": [{"amplitude": 1.0, "phase": 0}]}], {})
    with pytest.raises(InputError, match="bands"):
        write_results(p, [{"dc": 1.0, "bands": [7]}], {})
    with pytest.raises(InputError, match="provenance"):
        write_results(p, [{"dc": 1.0}], "nufft")
    assert not p.exists() and not list(tmp_path.iterdir())  # nothing half-written
    write_results(p, [{"dc": 1.0}], {})
    with pytest.raises(StorageError, match="already exists"):
        write_results(p, [{"dc": 2.0}], {})
    write_results(p, [{"dc": 2.0}], {}, overwrite=True)
    assert read_results(p).to_list() == [{"dc": 2.0, "components": [], "bands": []}]
    assert [q.name for q in tmp_path.iterdir()] == ["r.zarr"]


def test_pixels_with_different_band_counts_round_trip(tmp_path):
    """One plan per pixel (adaptive): 2, 0 and 3 bands; the store is ragged."""
    px = [
        {"dc": 1.0, "components": [], "bands": [{"fmin": 0.0, "name": "a"}, {"fmin": 5.0}]},
        {"dc": 2.0, "components": [], "bands": []},
        {
            "dc": 3.0,
            "components": [{"frequency": 9.0, "amplitude": 1.0, "phase": 0.5, "band": 2}],
            "bands": [{"fmin": 1.0}, {"fmin": 2.0, "name": "c"}, {"fmin": 3.0}],
        },
    ]
    p = tmp_path / "r.zarr"
    write_results(p, px, {}, nx=3, ny=1)
    res = read_results(p)
    assert res.n_bands is None
    expect = [
        {**r, "bands": [{"fmin": b["fmin"], "name": b.get("name")} for b in r["bands"]]} for r in px
    ]
    assert res.to_list() == expect
    g = zarr.open_group(str(p), mode="r")
    np.testing.assert_array_equal(g["band_offsets"][:], [0, 2, 2, 5])
    np.testing.assert_array_equal(g["bands/fmin"][:], [0.0, 5.0, 1.0, 2.0, 3.0])


def test_results_missing_array(tmp_path):
    p = tmp_path / "r.zarr"
    write_results(p, _pixels(), {"engine": "x"})
    (p / "dc" / "c" / "0").unlink()
    with pytest.raises(StorageError, match="'dc' chunk 0"):
        read_results(p)


_finite = st.floats(-1e12, 1e12, allow_nan=False)
_component = st.fixed_dictionaries(
    {"frequency": st.floats(0, 1e11), "amplitude": _finite, "phase": st.floats(-math.pi, math.pi)}
)
_pixel = st.fixed_dictionaries(
    {
        "dc": _finite,
        "components": st.lists(_component, max_size=4),
        "bands": st.lists(st.fixed_dictionaries({"threshold": _finite}), min_size=1, max_size=1),
    }
)


@settings(
    max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(pixels=st.lists(_pixel, min_size=1, max_size=6))
def test_results_round_trip_property(tmp_path_factory, pixels):
    p = tmp_path_factory.mktemp("res") / "r.zarr"
    write_results(p, pixels, {"engine": "prop"})
    assert read_results(p).to_list() == pixels
