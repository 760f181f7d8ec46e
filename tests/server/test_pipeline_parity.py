"""One pipeline: every job kind through the real daemon equals ``fluxprobe probe`` on the
same dataset (issue 10, item 4), and progress covers the whole job (item 7).

The daemon runs a simulated lab whose SPAD loses 96 % of its photons to a 250 ns dead
time (100 Mcps incident): a stiff input on which jobs and the CLI used to drift (the
daemon compensated after a scan that found nothing and returned 0.038 of the dc).  Ground
truth is the scene's analytic flux.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from server_helpers import ThreadServer, make_tokens

from fluxprobe.cli.main import main
from fluxprobe.client.http import Client
from fluxprobe.probing.simulate import scene_from_dict

DEAD = 250e-9
SCENE = {
    "name": "dead-time lab",
    "exposure_s": 1.0,
    "resolution_s": 4e-12,
    "seed": 11,
    "sources": [
        {
            "type": "sinusoids",
            "dc_cps": 1e8,
            "tones": [
                {"frequency_hz": 6100.0, "amplitude_cps": 8e7, "phase_rad": 0.5},
                {"frequency_hz": 17300.0, "amplitude_cps": 1.5e7, "phase_rad": -1.0},
            ],
        }
    ],
    "detector": {"dead_time_s": DEAD},
}
TRUTH_DC, TRUTH_LINES = scene_from_dict(SCENE).lines(1e5)


@pytest.fixture(scope="module")
def dlab(tmp_path_factory):
    """A daemon on the dead-time scene, an acquisition (5 ms) and a 2 x 1 scan (4 ms)."""
    data = tmp_path_factory.mktemp("daemon")
    scene = data / "scene.json"
    scene.write_text(json.dumps(SCENE))
    tokens = make_tokens(data)
    with ThreadServer(data, lab_scene=str(scene)) as srv:
        with Client(srv.url, tokens["operator"]) as op:
            acq = op.wait_acquisition(op.acquire(exposure_s=0.005).id, timeout_s=120)
            sc = op.wait_scan(op.scan(2, 1, 0.004).id, timeout_s=120)
        assert acq.state == "complete" and sc.state == "complete", (acq, sc)
        srv.tokens = tokens
        srv.acq, srv.scan = acq.dataset_id, sc.dataset_id
        yield srv


def _store(lab, ds_id):
    return str(lab.settings.data_dir / "datasets" / f"{ds_id}.zarr")


def _cli(*args) -> None:
    assert main([str(a) for a in args]) == 0, args


def _submit(lab, capsys, ds_id, args) -> str:
    capsys.readouterr()
    _cli("jobs", "submit", ds_id, *args, "--server", lab.url, "--token", lab.tokens["analyst"])
    return capsys.readouterr().out.strip().splitlines()[-1]


def _same(job: dict, cli: dict) -> None:
    """Identical frequencies; dc, amplitudes and phases equal to float round-off."""
    assert job["n_timestamps"] == cli["n_timestamps"] and job["exposure"] == cli["exposure"]
    assert job["dc"] == pytest.approx(cli["dc"], rel=1e-12, abs=1e-9)
    fj = [c["frequency"] for c in job["components"]]
    assert fj == [c["frequency"] for c in cli["components"]]
    for a, b in zip(job["components"], cli["components"]):
        assert a["amplitude"] == pytest.approx(b["amplitude"], rel=1e-9, abs=1e-6)
        d = math.remainder(a["phase"] - b["phase"], 2 * math.pi)
        assert abs(d) < 1e-9
    assert job["dead_time"]["applied"] == cli["dead_time"]["applied"]
    assert job.get("adaptive", {}).get("mode") == cli.get("adaptive", {}).get("mode")
    assert len(job["bands"]) == len(cli["bands"])


def _near(comps, f, tol=20.0):
    hit = [c for c in comps if abs(c["frequency"] - f) < tol]
    assert len(hit) == 1, (f, comps)
    return hit[0]


ACQ_KINDS = {
    "bands": ["--band", "0:60e3"],
    "fmax": ["--fmax", "1e5"],
    "frequencies": ["--frequencies", "6100,17300,0"],
    "dead-time": ["--band", "0:60e3", "--dead-time", DEAD],
    "dead-time-exhaustive": ["--fmax", "6e4", "--exhaustive", "--dead-time", DEAD],
    "dead-time-frequencies": ["--frequencies", "FILE", "--dead-time", DEAD],
}
SCAN_KINDS = {
    "bands": (["--band", "0:60e3"], None),
    "fmax": (["--fmax", "1e5"], None),
    "frequencies": (["--frequencies", "6100,17300"], None),
    "dead-time": (["--band", "0:60e3", "--dead-time", DEAD], 1),
}


def test_every_job_kind_equals_the_cli_on_the_same_dataset(dlab, tmp_path, capsys):
    ff = tmp_path / "f.txt"
    ff.write_text("# known lines\n6100\n17300\n0\n")

    def args_of(a):
        return [ff if x == "FILE" else x for x in a]

    # submit everything first: the daemon works while the CLI computes here
    jobs = {}
    for kind, a in ACQ_KINDS.items():
        jobs["acq", kind] = _submit(dlab, capsys, dlab.acq, args_of(a))
    for kind, (a, pixel) in SCAN_KINDS.items():
        extra = ["--pixels", str(pixel)] if pixel is not None else []
        jobs["scan", kind] = _submit(dlab, capsys, dlab.scan, [*args_of(a), *extra])
    cli = {}
    for kind, a in ACQ_KINDS.items():
        out = tmp_path / f"acq-{kind}.json"
        _cli("probe", _store(dlab, dlab.acq), *args_of(a), "-o", out, "-q")
        cli["acq", kind] = json.loads(out.read_text())
    for kind, (a, pixel) in SCAN_KINDS.items():
        out = tmp_path / f"scan-{kind}.json"
        extra = ["--pixel", str(pixel)] if pixel is not None else []
        _cli("probe", _store(dlab, dlab.scan), *args_of(a), *extra, "-o", out, "-q")
        cli["scan", kind] = json.loads(out.read_text())
    with Client(dlab.url, dlab.tokens["analyst"]) as an:
        done = {k: an.wait_job(j, timeout_s=180) for k, j in jobs.items()}
    for key, job in done.items():
        assert job.state == "done", (key, job.error)
        assert job.progress == 1.0
        res, mine = job.result, cli[key]
        if key[0] == "acq":
            _same(res, mine)
        elif SCAN_KINDS[key[1]][1] is None:  # every pixel: the scan form on both sides
            assert res["pixels"] == mine["pixels"] == [0, 1] and res["nx"] == mine["nx"] == 2
            for a, b in zip(res["results"], mine["results"]):
                _same(a, b)
        else:  # one chosen pixel: the job's only result equals `probe --pixel`
            assert res["pixels"] == [SCAN_KINDS[key[1]][1]]
            _same(res["results"][0], mine)
    # the kinds do what they say on this stream
    acq = {k: cli["acq", k] for k in ACQ_KINDS}
    # 0 Hz in --frequencies is the dc term, not a component (issue 11, exact inputs)
    assert [c["frequency"] for c in acq["frequencies"]["components"]] == [6100.0, 17300.0]
    assert acq["fmax"]["adaptive"]["mode"] == "adaptive"
    assert acq["bands"]["dc"] < 0.05 * TRUTH_DC  # 96 % of the photons lost
    (f1, a1, _), (f2, a2, _) = TRUTH_LINES
    for kind in ("dead-time", "dead-time-exhaustive", "dead-time-frequencies"):
        r = acq[kind]
        assert r["dead_time"]["applied"], kind
        assert r["dc"] == pytest.approx(TRUTH_DC, rel=0.03), kind
        assert _near(r["components"], f1)["amplitude"] == pytest.approx(a1, rel=0.05), kind
        assert _near(r["components"], f2)["amplitude"] == pytest.approx(a2, rel=0.1), kind
    r = cli["scan", "dead-time"]
    assert r["dc"] == pytest.approx(TRUTH_DC, rel=0.03)
    assert _near(r["components"], f1)["amplitude"] == pytest.approx(a1, rel=0.05)


def test_job_validation_is_the_clis(dlab, tmp_path, capsys):
    from fluxprobe.errors import InputError

    with Client(dlab.url, dlab.tokens["analyst"]) as an:
        with pytest.raises(InputError, match="dead_time_s needs explicit bands") as e:
            an.submit_job(dlab.acq, fmax_hz=1e5, dead_time_s=DEAD)
        assert e.value.status_code == 422
        with pytest.raises(InputError, match="exhaustive needs fmax_hz"):
            an.submit_job(dlab.acq, bands=["0:1e3"], exhaustive=True)
        with pytest.raises(InputError, match="not several"):
            an.submit_job(dlab.scan, bands=["0:1e3"], frequencies_hz=[5.0])
        with pytest.raises(InputError, match="drop channel"):
            an.submit_job(dlab.scan, bands=["0:1e3"], channel=1)
    p = tmp_path / "r.json"
    capsys.readouterr()
    assert (
        main(
            ["probe", _store(dlab, dlab.acq), "--fmax", "1e5", "--dead-time", "1e-7", "-o", str(p)]
        )
        == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--dead-time needs explicit --band or --fmax --exhaustive" in err[0]
    assert not p.exists()


def test_scan_store_of_per_pixel_plans_keeps_each_pixels_bands(dlab):
    """fmax_hz on a scan: one adaptive plan per pixel; the results store keeps each
    pixel's own bands (they may differ in number)."""
    from fluxprobe.storage import read_results

    with Client(dlab.url, dlab.tokens["analyst"]) as an:
        job = an.wait_job(an.submit_job(dlab.scan, fmax_hz=1e5).id, timeout_s=120)
    assert job.state == "done", job.error
    store = read_results(dlab.settings.data_dir / "results" / job.result_store)
    assert store.n_pixels == 2 and store.attrs["nx"] == 2
    for i, r in enumerate(job.result["results"]):
        assert len(store.pixel(i)["bands"]) == len(r["bands"])
        assert [c["frequency"] for c in store.pixel(i)["components"]] == [
            c["frequency"] for c in r["components"]
        ]
    assert np.all(np.isfinite(store.dc))
