"""The seed's simulations in their quick mode, through ``fluxprobe experiment NAME --quick``
(issue 4 item 6): each writes its JSON table and PNG plots, and its numbers show the seed's
qualitative findings.  Every run is deterministic (fixed seeds)."""

import json

import pytest

from fluxprobe.cli.main import main


def _run(tmp_path_factory, name):
    out = tmp_path_factory.mktemp(name)
    assert main(["experiment", name, "--quick", "--output", str(out)]) == 0
    stem = name.replace("-", "_")
    data = json.loads((out / f"{stem}.json").read_text())
    pngs = sorted(out.glob(f"{stem}_*.png"))
    assert pngs and all(p.stat().st_size > 5000 for p in pngs)
    assert data["name"] == name and data["mode"] == "quick"
    return data


@pytest.fixture(scope="module")
def pulse(tmp_path_factory):
    return _run(tmp_path_factory, "pulse-train")


@pytest.fixture(scope="module")
def dead(tmp_path_factory):
    return _run(tmp_path_factory, "dead-time")


@pytest.fixture(scope="module")
def normal(tmp_path_factory):
    return _run(tmp_path_factory, "normality")


@pytest.fixture(scope="module")
def nlos(tmp_path_factory):
    return _run(tmp_path_factory, "nlos")


def test_pulse_train_oracle_le_probing_le_histogram_above_100_timestamps(pulse):
    (train,) = pulse["summary"]["trains"]
    big = [e for e in train["per_exposure"] if e["mean_n"] > 100]
    assert len(big) == 3
    for e in big:
        assert e["rmse_oracle"] <= e["rmse_probing"] <= e["rmse_histogram"], e
    # more timestamps, smaller probing error
    assert big[-1]["rmse_probing"] < 0.6 * big[0]["rmse_probing"]
    # the reconstructed 80 ps pulse has the right width and position (longest exposure)
    p = train["pulse_longest_exposure"]
    assert abs(p["fwhm_probing_s"] - 80e-12) < 20e-12
    assert abs(p["peak_probing_s"] - 25e-9) < 10e-12
    assert 0.85 < train["throughput"] < 0.93  # 1/(1 + 500 kpps × 250 ns) ≈ 0.89


def test_dead_time_compensation_at_96_percent_loss(dead):
    cells = {(c["rate_cps"], c["n_tones"]): c for c in dead["summary"]["cells"]}
    for n in (1, 5):
        hi = cells[(1e8, n)]
        assert hi["loss_fraction"] > 0.95
        assert hi["tones_detected"] == n  # Algorithm 1 with the renewal-corrected CFAR
        assert abs(hi["amp_ratio_compensated_mean"] - 1) < 0.05
        assert abs(hi["amp_ratio_oracle_mean"] - 1) < 0.05
        assert hi["amp_ratio_uncompensated_mean"] < 0.02  # biased low by ×50 and more
        assert abs(hi["dc_ratio_compensated"] - 1) < 0.02
        assert hi["dc_ratio_uncompensated"] < 0.05
        assert hi["rmse_rel_compensated"] < 0.1 < 0.9 < hi["rmse_rel_uncompensated"]
        lo = cells[(1e6, n)]
        assert abs(lo["amp_ratio_compensated_mean"] - 1) < 0.05
        assert lo["amp_ratio_uncompensated_mean"] < 0.75  # 20% loss: already biased low
    # Eq. 7's Poisson threshold misses the compressed lines of 5 tones at 100 Mpps
    assert cells[(1e8, 5)]["tones_detected_poisson"] < 5


def test_probing_measurements_are_normal_from_10_timestamps(normal):
    per_n = {r["n_mean"]: r for r in normal["summary"]["per_n"]}
    assert per_n[2]["max_ks"] > 0.06 and per_n[2]["min_p"] < 1e-10
    for n in (10, 50):
        assert per_n[n]["max_ks"] < 0.04
    assert per_n[2]["max_ks"] > 3 * per_n[50]["max_ks"]
    for row in normal["table"]:
        if row["n_mean"] >= 10:
            assert row["sample_var_re"] == pytest.approx(row["var_re"], rel=0.1)
            assert row["sample_var_im"] == pytest.approx(row["var_im"], rel=0.1)


def test_nlos_probing_keeps_contrast_where_binning_is_binary(nlos):
    rows = nlos["table"]
    assert all(r["levels_binning"] <= 2 for r in rows)
    assert all(r["levels_probing"] >= 64 for r in rows)
    for r in rows:
        assert r["psnr_oracle"] > max(r["psnr_probing"], r["psnr_binning"])
        assert r["corr_oracle"] > max(r["corr_probing"], r["corr_binning"])
    assert rows[-1]["corr_probing"] > rows[-1]["corr_binning"]
    assert rows[-1]["corr_probing"] > rows[0]["corr_probing"]
