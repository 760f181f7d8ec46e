"""The one processing pipeline (probing.pipeline): requests, validation, progress."""

from __future__ import annotations

import numpy as np
import pytest

from fluxprobe.errors import AliasingError, InputError, PlanError
from fluxprobe.probing.pipeline import ProbeRequest, parse_frequency_list, run_probe
from fluxprobe.probing.simulate import scene_from_dict, simulate
from fluxprobe.probing.stream import Stream

D = 250e-9


@pytest.fixture(scope="module")
def lossy():
    """100 Mcps incident behind 250 ns dead time (96 % of photons lost), 5 ms."""
    scene = scene_from_dict(
        {
            "exposure_s": 0.005,
            "seed": 4,
            "sources": [
                {
                    "type": "sinusoids",
                    "dc_cps": 1e8,
                    "tones": [{"frequency_hz": 6100.0, "amplitude_cps": 8e7, "phase_rad": 0.5}],
                }
            ],
            "detector": {"dead_time_s": D},
        }
    )
    return scene, simulate(scene)


def _record():
    calls = []
    return calls, lambda d, t: calls.append((int(d), int(t)))


def _monotone_to_the_end(calls):
    assert calls, "no progress reported"
    totals = {t for _, t in calls}
    assert len(totals) == 1, totals
    dones = [d for d, _ in calls]
    assert all(a <= b for a, b in zip(dones, dones[1:])), dones
    assert dones[-1] == calls[-1][1]


def test_progress_covers_fitting_and_compensation(lossy):
    scene, s = lossy
    calls, cb = _record()
    r = run_probe(s, ProbeRequest.build(bands=["0:30e3"], dead_time_s=D), progress=cb)
    _monotone_to_the_end(calls)
    scanned = sum(b["n_frequencies"] for b in r["bands"])
    total = calls[-1][1]
    assert total >= 4 * scanned  # fits (and the dead-time solve) have their share
    # once every frequency is scanned the bar is not full: the fits and the solve follow
    after_scan = [d for d, _ in calls if d >= scanned]
    assert after_scan[0] < total
    assert r["dead_time"]["applied"] and r["dc"] == pytest.approx(scene.lines(1e4)[0], rel=0.03)


def test_progress_of_adaptive_and_oracle_runs(lossy):
    _, s = lossy
    for req in (
        ProbeRequest.build(fmax_hz=1e5),
        ProbeRequest.build(frequencies_hz=[6100.0, 0.0], dead_time_s=D),
    ):
        calls, cb = _record()
        run_probe(s, req, progress=cb)
        _monotone_to_the_end(calls)


def test_a_stream_too_sparse_for_a_coarse_pass_is_scanned_exhaustively():
    # 40 photons in 10 ms: the adaptive coarse window (1 ms) holds ~4
    rng = np.random.default_rng(3)
    ticks = np.sort(rng.integers(0, 2_500_000_000, 40))
    s = Stream(ticks, 4e-12, 0.01)
    r = run_probe(s, ProbeRequest.build(fmax_hz=2e4))
    assert r["adaptive"]["mode"] == "exhaustive" and "coarse window" in r["adaptive"]["reason"]
    exhaustive = run_probe(s, ProbeRequest.build(fmax_hz=2e4, exhaustive=True))
    assert [b["n_frequencies"] for b in r["bands"]] == [
        b["n_frequencies"] for b in exhaustive["bands"]
    ]
    assert r["components"] == exhaustive["components"]


@pytest.mark.parametrize(
    "fields, cli, api",
    [
        ({}, "give at least one --band", "give either bands"),
        ({"bands": ["1:2"], "fmax_hz": 5.0}, "exclusive", "not several"),
        ({"bands": ["1:2"], "exhaustive": True}, "--exhaustive needs --fmax", "exhaustive needs"),
        ({"fmax_hz": 1e5, "dead_time_s": D}, "--dead-time needs", "dead_time_s needs explicit"),
        ({"bands": ["1:2"], "alpha": 1.5}, "--alpha", "alpha must be"),
        ({"bands": ["1:2"], "engine": "gpu"}, "--engine", "engine must be"),
        ({"bands": ["1:2"], "precision": "half"}, "--precision", "precision must be"),
        ({"frequencies_hz": [1.0, float("nan")]}, "index 1", "index 1"),
    ],
)
def test_validation_speaks_each_callers_names(fields, cli, api):
    with pytest.raises(InputError, match=cli):
        ProbeRequest.build(names="cli", **fields)
    with pytest.raises(InputError, match=api):
        ProbeRequest.build(names="api", **fields)


def test_bad_bands_and_aliasing_are_refused_before_running():
    with pytest.raises(PlanError, match="bad band"):
        ProbeRequest.build(bands=["1000-2000"])
    req = ProbeRequest.build(bands=["1e9:2e11"])
    with pytest.raises(AliasingError, match="Nyquist"):
        req.check(4e-12, 0.1)
    with pytest.raises(AliasingError):
        ProbeRequest.build(frequencies_hz=[1e12]).check(4e-12, 0.1)
    assert ProbeRequest.build(frequencies_hz=[1e12], allow_aliasing=True).check(4e-12, 0.1) == 1
    # per-stream counts: 0.6/W steps (1/W with dead time), exactly
    assert ProbeRequest.build(bands=["0:6000"]).check(4e-12, 0.1) == 6000 * 0.1 / 0.6 + 1
    assert ProbeRequest.build(bands=["0:6000"], dead_time_s=D).check(4e-12, 0.1) == 601


def test_float32_detection_tier_gives_the_double_scans_components():
    """The pipeline's ``precision="float32"`` (the tier of probing.nufft32) on a multi-tone
    stream with lines near the threshold: the same components, to round-off."""
    scene = scene_from_dict(
        {
            "exposure_s": 0.05,
            "seed": 11,
            "sources": [
                {
                    "type": "sinusoids",
                    "dc_cps": 1e6,
                    "tones": [
                        {"frequency_hz": f, "amplitude_cps": a, "phase_rad": 0.3 * i}
                        for i, (f, a) in enumerate(
                            [(1.1e4, 6e5), (2.37e5, 2e5), (3.3e6, 1.2e5), (7.71e6, 3.6e4)]
                        )
                    ],
                }
            ],
        }
    )
    s = simulate(scene)
    runs = [
        # 0:4e7: sub-bands of 2^18 ≥ 4·M, where the tier runs (probing.nufft32.tier_pays)
        run_probe(s, ProbeRequest.build(bands=["0:4e7"], precision=p))
        for p in ("float64", "float32")
    ]
    f64, f32 = ([(c["frequency"], c["amplitude"]) for c in r["components"]] for r in runs)
    assert len(f64) >= 3 and len(f32) == len(f64)
    np.testing.assert_allclose(np.asarray(f32), np.asarray(f64), rtol=1e-9, atol=1e-6)
    assert all(b["precision"] == "float32" and "candidates" in b["tier"] for b in runs[1]["bands"])
    assert all("precision" not in b for b in runs[0]["bands"])


def test_request_round_trips_as_a_dict():
    req = ProbeRequest.build(
        fmax_hz=1e6,
        exhaustive=True,
        alpha=1e-4,
        dead_time_s=D,
        eps=1e-8,
        max_frequencies=1e7,
        precision="float32",
    )
    again = ProbeRequest.from_dict(req.to_dict())
    assert again == req and again.mode == "exhaustive" and again.max_frequencies == 10**7
    assert [(b.fmin_hz, b.fmax_hz) for b in again.band_specs()] == [(0.0, 1e6)]


def test_frequency_lists():
    assert parse_frequency_list("1234.5, 5e4,0") == (1234.5, 5e4, 0.0)
    assert parse_frequency_list("# lines\n1\n2, 3\n\n4 # four\n", what="f.txt") == (1, 2, 3, 4)
    with pytest.raises(InputError, match="f.txt:2: not a frequency: 'x'"):
        parse_frequency_list("1\nx\n", what="f.txt")
    with pytest.raises(InputError, match="no frequencies"):
        parse_frequency_list("# nothing\n")
