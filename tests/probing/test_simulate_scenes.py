"""Scene models: analytic lines vs the analytic flux, exact time shifts, validation, files."""

from __future__ import annotations

import json
import math
from fractions import Fraction
from importlib import resources

import numpy as np
import pytest

from fluxprobe.errors import SceneError
from fluxprobe.probing.simulate import load_scene, scene_from_dict
from fluxprobe.probing.simulate.lab import lab_scene


def _scene(sources, exposure_s=1.0):
    return scene_from_dict({"exposure_s": exposure_s, "sources": sources})


def _fft_lines(scene, period, n=2**16):
    t = np.arange(n) * (period / n)
    c = np.fft.rfft(scene.flux(t)) / n
    return c


@pytest.mark.parametrize(
    "spec,period,tol",
    [
        (
            {
                "type": "gated",
                "frequency_hz": 100.0,
                "duty": 0.3,
                "phase_rad": 0.7,
                "edge_s": 2e-4,
                "source": {
                    "type": "sinusoids",
                    "dc_cps": 1e5,
                    "tones": [{"frequency_hz": 1000.0, "amplitude_cps": 5e4, "phase_rad": 0.3}],
                },
            },
            0.01,
            1e-2,
        ),
        (
            {
                "type": "bulb",
                "mean_cps": 1e5,
                "mains_hz": 50.0,
                "modulation": 0.7,
                "phase_rad": 0.4,
            },
            0.01,
            1e-3,
        ),
        (
            {"type": "led_pwm", "mean_cps": 1e5, "pwm_hz": 100.0, "duty": 0.25, "edge_s": 1e-4},
            0.01,
            1e-2,
        ),
        (
            {
                "type": "sampled",
                "values_cps": [1e4, 3e4, 0, 2e4],
                "period_s": 1e-2,
                "delay_s": 1e-3,
            },
            0.01,
            1e-2,
        ),
        (
            {
                "type": "sampled",
                "values_cps": [1e4, 3e4, 0, 2e4],
                "period_s": 1e-2,
                "interpolation": "linear",
                "delay_s": 3e-3,
            },
            0.01,
            1e-3,
        ),
    ],
    ids=["gated", "bulb", "led_pwm", "sampled-constant", "sampled-linear"],
)
def test_lines_are_the_fourier_series_of_the_flux(spec, period, tol):
    """Every listed line equals the FFT of the exact flux (the FFT's own aliasing error is
    the tolerance, in cps); the DC is the mean."""
    sc = _scene([spec])
    dc, ls = sc.lines(3000.0)
    c = _fft_lines(sc, period)
    assert dc == pytest.approx(c[0].real, rel=1e-6)
    assert ls, "no lines"
    for f, a, ph in ls:
        k = round(f * period)
        assert abs(f * period - k) < 1e-9
        assert abs(a - 2 * abs(c[k])) < max(tol * a, 0.05), (f, a, 2 * abs(c[k]))
        if a > 100:
            assert abs(math.remainder(ph - np.angle(c[k]), 2 * math.pi)) < 1e-3


def test_gated_pulse_train_lines_are_sidebands_of_the_laser_harmonics():
    sc = _scene(
        [
            {
                "type": "gated",
                "frequency_hz": 108.0,
                "duty": 0.5,
                "line_harmonics": 8,
                "source": {
                    "type": "pulse_train",
                    "repetition_hz": 20e6,
                    "fwhm_s": 83e-12,
                    "mean_cps": 1e5,
                },
            }
        ]
    )
    dc, ls = sc.lines(40.001e6)
    assert dc == pytest.approx(5e4)
    f = np.array([x[0] for x in ls])
    # sidebands 20 MHz ± k·108 Hz (odd k only for a 50 % gate) and the gate harmonics
    assert np.any(np.isclose(f, 20e6 + 108.0, rtol=0, atol=1e-6))
    assert not np.any(np.isclose(f, 20e6 + 216.0, rtol=0, atol=1e-6))
    assert sc.built_sources()[0].truncated_power() < 0.05


@pytest.mark.parametrize(
    "spec",
    [
        {
            "type": "pulse_train",
            "repetition_hz": 20e6,
            "fwhm_s": 83e-12,
            "mean_cps": 1e5,
            "delay_s": 3e-9,
        },
        {
            "type": "gated",
            "frequency_hz": 108.0,
            "duty": 0.3,
            "edge_s": 1e-5,
            "source": {
                "type": "sinusoids",
                "dc_cps": 1e5,
                "tones": [{"frequency_hz": 1e6 + 0.37, "amplitude_cps": 5e4}],
            },
        },
        {"type": "sampled", "values_cps": [1.0, 5.0, 2.0], "period_s": 1.7e-6},
        {"type": "bulb", "mean_cps": 1e4, "mains_hz": 60.0, "modulation": 0.5},
    ],
)
def test_shifted_sources_are_exact_an_hour_later(spec):
    """``shifted(offset)`` must equal the flux at ``t + offset`` computed in exact
    arithmetic: an hour into the stream, float64 seconds alone would be ~0.5 ns off."""
    src = _scene([spec]).built_sources()[0]
    offset = Fraction(3600) + Fraction(123456789, 10**12)
    sh = src.shifted(offset)
    t = np.linspace(0, 200e-9, 50001)
    # reference: reduce the offset modulo the source's period exactly first
    period = {
        "pulse_train": Fraction(1) / Fraction(20e6),
        "gated": None,
        "sampled": Fraction(1.7e-6),
        "bulb": Fraction(1) / Fraction(120.0),
    }[spec["type"]]
    if period is None:  # gated sinusoid: check against a directly built phase
        g = sh.modulator
        ref_gate_phase = (Fraction(108.0) * offset) % 1
        assert math.isclose(
            math.remainder(g.phase_rad - 2 * math.pi * float(ref_gate_phase), 2 * math.pi),
            0.0,
            abs_tol=1e-12,
        )
        tone_ph = sh.source.tones[0][2]
        ref = 2 * math.pi * float((Fraction(1e6 + 0.37) * offset) % 1)
        assert abs(math.remainder(tone_ph - ref, 2 * math.pi)) < 1e-9
        return
    red = float(offset - (offset // period) * period)
    np.testing.assert_allclose(
        sh.flux(t), src.flux(t + red), rtol=1e-6, atol=1e-9 * float(np.max(src.flux(t + red)))
    )


def test_tof_delays_the_flux():
    base = {
        "type": "pulse_train",
        "repetition_hz": 20e6,
        "fwhm_s": 83e-12,
        "mean_cps": 1e5,
        "delay_s": 10e-9,
    }
    a = _scene([base])
    b = _scene([{**base, "tof_m": 0.3}])  # 0.3 m ≈ 1.0007 ns
    dt = 0.3 / 299_792_458
    t = np.linspace(9e-9, 13e-9, 4001)
    np.testing.assert_allclose(b.flux(t + dt), a.flux(t), rtol=1e-7, atol=1e-3)
    c = _scene(
        [
            {
                "type": "sinusoids",
                "dc_cps": 10.0,
                "delay_s": 1e-4,
                "tones": [{"frequency_hz": 1000.0, "amplitude_cps": 5.0}],
            }
        ]
    )
    assert c.flux(np.array([1e-4]))[0] == pytest.approx(15.0)


@pytest.mark.parametrize(
    "bad,match",
    [
        (
            {
                "type": "gated",
                "frequency_hz": 100,
                "duty": 0.1,
                "edge_s": 2e-3,
                "source": {"type": "dc", "rate_cps": 1},
            },
            "edge_s",
        ),
        (
            {
                "type": "gated",
                "frequency_hz": 100,
                "duty": 1.5,
                "source": {"type": "dc", "rate_cps": 1},
            },
            "duty",
        ),
        ({"type": "projector", "mean_cps": 1e6}, "exactly one"),
        ({"type": "projector", "mean_cps": 1e6, "frames": [[[1, 2], [3]]]}, "equal-sized"),
        ({"type": "sampled", "values_cps": [-1.0]}, "values_cps"),
        ({"type": "bulb", "mean_cps": 1e5, "modulation": 2}, "modulation"),
        ({"type": "laser"}, "type"),
    ],
)
def test_bad_specs_are_one_line_scene_errors(bad, match):
    with pytest.raises(SceneError, match=match) as info:
        _scene([bad])
    assert "\n" not in str(info.value)


def test_one_shot_sampled_flux_has_no_lines():
    sc = _scene([{"type": "sampled", "values_cps": [1.0, 2.0]}])
    with pytest.raises(SceneError, match="no line spectrum"):
        sc.lines(10.0)


def test_projector_flux_is_the_video_in_raster_order():
    frames = [[[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]], [[6.0, 5.0, 4.0], [3.0, 2.0, 1.0]]]
    slot, lr, fr = 1e-6, 0.5e-6, 2e-6
    sc = _scene(
        [
            {
                "type": "projector",
                "mean_cps": 1e5,
                "slot_s": slot,
                "line_retrace_s": lr,
                "frame_retrace_s": fr,
                "frames": frames,
            }
        ]
    )
    src = sc.built_sources()[0]
    t_line = 3 * slot + lr
    t_frame = 2 * t_line + fr
    assert src.period_s == pytest.approx(2 * t_frame)
    v = np.asarray(frames)
    gain = 1e5 * 2 * t_frame / (slot * v.sum())
    for f in range(2):
        for r in range(2):
            for c in range(3):
                t = f * t_frame + r * t_line + (c + 0.5) * slot
                assert sc.flux(np.array([t]))[0] == pytest.approx(gain * v[f, r, c])
    assert sc.flux(np.array([3 * slot + 0.25e-6]))[0] == 0.0  # line retrace is black
    assert np.mean(sc.flux(np.linspace(0, 2 * t_frame, 200001)[:-1])) == pytest.approx(
        1e5, rel=1e-3
    )


def test_yaml_scenes_and_packaged_examples(tmp_path):
    y = tmp_path / "s.yaml"
    y.write_text(
        "exposure_s: 0.1\nsources:\n  - type: led_pwm\n    mean_cps: 1.0e4\n"
        "    pwm_hz: 500\n    duty: 0.3\n"
    )
    assert load_scene(y).sources[0].type == "led_pwm"
    root = resources.files("fluxprobe.probing").joinpath("scenes")
    names = sorted(p.name for p in root.iterdir() if p.name.endswith(".json"))
    assert {"figure1.json", "tones.json", "pulse_train.json"} <= set(names)
    for name in names:
        sc = load_scene(root.joinpath(name))
        assert sc.exposure_s > 0
        json.loads(root.joinpath(name).read_text())


def test_lab_scenes_resolve_and_refuse_unknown_names(tmp_path):
    assert lab_scene("fan").name == "fan" and lab_scene("bottle").name == "bottle"
    assert lab_scene("tones").pixel_scene(1.0, 2.0).name == "tones"
    with pytest.raises(SceneError, match="unknown scene 'nope'"):
        lab_scene("nope")
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    with pytest.raises(SceneError, match="not valid JSON"):
        lab_scene(str(bad))
