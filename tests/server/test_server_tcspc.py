"""The TCSPC histogram endpoint on a real daemon on its default lab (the fan scene).

Ground truth is the lab scene itself: at the galvo position the SPAD sees one laser pulse
train, centred ``delay_s + tof_m/c`` after the laser's sync (modulo the 50 ns period; the
simulated lab's sync reaches the TDC divided by 2000 on marker bit 4).  The histogram's
peak must lie within two 200 ps bins of it (the detector jitter is 70 ps FWHM, the pulse
83 ps, and a T2 marker loses its 4 low tick bits: 60 ps at most).
"""

from __future__ import annotations

from fractions import Fraction

import httpx
import numpy as np
import pytest
from server_helpers import ThreadServer, make_tokens, wait_until

POSITION = (4.0, -2.0)  # off the fan, on panel B: one pulse train and ambient light


@pytest.fixture(scope="module")
def fan(tmp_path_factory):
    """A real daemon on the default simulated lab (lab_scene unset: the fan), unpaced."""
    data = tmp_path_factory.mktemp("fan-tcspc")
    tokens = make_tokens(data)
    with ThreadServer(data, lab_scene=None) as srv:
        srv.tokens = tokens
        yield srv


def _h(srv, who="analyst") -> dict:
    return {"Authorization": f"Bearer {srv.tokens[who]}"}


def _pulse_centre_s(x: float, y: float) -> float:
    """The scene's one pulse train at (x, y): its centre after the sync, mod the period."""
    from fluxprobe.probing.simulate.lab import lab_scene
    from fluxprobe.probing.simulate.sources import SPEED_OF_LIGHT_M_S

    lab = lab_scene("fan")
    trains = []

    def walk(s):
        if s["type"] == "pulse_train":
            trains.append(s)
        elif "source" in s:
            walk(s["source"])

    for s in lab.sources_at(x, y):
        walk(s)
    assert len(trains) == 1, trains
    p = trains[0]
    period = 1 / Fraction(repr(p["repetition_hz"]))
    t = Fraction(repr(p["delay_s"])) + Fraction(repr(p["tof_m"])) / SPEED_OF_LIGHT_M_S
    return float(t % period)


def test_histogram_peak_is_the_scenes_laser_pulse(fan):
    from fluxprobe.client.http import Client

    with Client(fan.url, fan.tokens["operator"]) as op:
        acq = op.wait_acquisition(op.acquire(exposure_s=0.5, position_deg=POSITION).id, 60)
    assert acq.state == "complete", acq.error
    r = httpx.get(
        fan.url + f"/api/v1/acquisitions/{acq.id}/histogram",
        params={"bins": 250},
        headers=_h(fan),
        timeout=30,
    )
    assert r.status_code == 200, r.text
    h = r.json()
    assert h["period_s"] == 5e-8 and h["period_source"] == "scene"
    assert h["bins"] == 250 and h["bin_s"] == pytest.approx(2e-10)
    assert h["sync"] == "marker bits 4" and h["periods_per_sync"] == 2000.0
    assert h["n_sync"] == pytest.approx(0.5 * 1e4, abs=1) and h["complete"]
    counts = np.array(h["counts"])
    assert counts.sum() == h["n_photons"] == h["n_records"] - h["n_before_sync"]
    assert h["n_before_sync"] < 0.001 * h["n_records"]  # only the first 100 µs
    truth = _pulse_centre_s(*POSITION)
    peak = (int(np.argmax(counts)) + 0.5) * h["bin_s"]
    assert abs(peak - truth) <= 2 * h["bin_s"], (peak, truth)
    # the pulse towers over the ambient floor (4 kcps spread over 250 bins)
    assert counts.max() > 20 * np.median(counts)
    # the same through the dataset route, with the period given
    r2 = httpx.get(
        fan.url + f"/api/v1/datasets/{acq.dataset_id}/histogram",
        params={"bins": 250, "period_s": 5e-8},
        headers=_h(fan),
        timeout=30,
    )
    assert r2.status_code == 200 and r2.json()["counts"] == h["counts"]
    assert r2.json()["period_source"] == "query"


def test_histogram_while_the_acquisition_runs(fan):
    from fluxprobe.client.http import Client

    with Client(fan.url, fan.tokens["operator"]) as op:
        acq = op.acquire(exposure_s=600, position_deg=POSITION)  # stopped long before its end
        url = fan.url + f"/api/v1/acquisitions/{acq.id}/histogram"

        def live():
            r = httpx.get(url, headers=_h(fan), timeout=30)
            # polled from the moment the run is queued: while its store is being created
            # the answer is "no data yet" (409), never a half-made store's 500
            assert r.status_code in (200, 409), r.text
            return r.status_code == 200 and r.json()["n_photons"] > 0 and r.json()

        first = wait_until(live, 60, "a histogram of the running acquisition", poll_s=0.2)
        assert not first["complete"]
        wait_until(
            lambda: (
                httpx.get(url, headers=_h(fan), timeout=30).json()["n_photons"] > first["n_photons"]
            ),
            60,
            "the live histogram to grow",
            poll_s=0.2,
        )
        op.stop_acquisition(acq.id)
        done = op.wait_acquisition(acq.id, 60)
    assert done.state == "aborted"  # a stopped acquisition: a shorter, whole store
    last = httpx.get(url, headers=_h(fan), timeout=30).json()
    assert last["complete"] and last["n_photons"] >= first["n_photons"]
    # the polls fold incrementally; one fold of the whole closed store (another cache
    # key: the same period, given) must give the same counts
    whole = httpx.get(url, params={"period_s": 5e-8}, headers=_h(fan), timeout=30).json()
    assert whole["counts"] == last["counts"] and whole["period_source"] == "query"
    assert sum(last["counts"]) == last["n_photons"] == last["n_records"] - last["n_before_sync"]


def test_a_store_without_sync_is_refused_with_the_reason(fan, tmp_path):
    f = tmp_path / "nosync.npy"
    np.save(f, np.arange(0, 10**9, 997, dtype=np.int64))
    with open(f, "rb") as fh:
        r = httpx.post(
            fan.url + "/api/v1/datasets",
            files={"file": ("nosync.npy", fh, "application/octet-stream")},
            data={"resolution_s": "4e-12"},
            headers=_h(fan),
            timeout=60,
        )
    assert r.status_code == 201, r.text
    ds = r.json()["id"]
    r = httpx.get(fan.url + f"/api/v1/datasets/{ds}/histogram", headers=_h(fan), timeout=30)
    assert r.status_code == 409 and "no sync edges" in r.json()["detail"], r.text
    bad = [
        ("/api/v1/acquisitions/acq_nope/histogram", {}, 404),
        (f"/api/v1/datasets/{ds}/histogram", {"bins": 0}, 422),
        (f"/api/v1/datasets/{ds}/histogram", {"period_s": -1}, 422),
    ]
    for path, params, code in bad:
        r = httpx.get(fan.url + path, params=params, headers=_h(fan), timeout=30)
        assert r.status_code == code, (path, r.text)
    r = httpx.get(fan.url + f"/api/v1/datasets/{ds}/histogram", timeout=30)
    assert r.status_code == 401
