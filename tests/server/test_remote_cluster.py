"""The shared queue beyond one host (issue 22): a daemon whose Dask workers share nothing
with it but the network and an S3-protocol object store.

A real moto S3 server, a ``dask scheduler`` and two ``dask worker`` processes run on
loopback, each with its own cwd, HOME and TMPDIR; the workers run in their own mount
namespace where the daemon's data dir is an empty tmpfs (``unshare -m``; checked below: they
see nothing there).  The daemon (a real uvicorn) sends them an upload → probe job, a scan →
image → render chain, a job it cancels, a job whose worker is SIGKILLed (it runs again on
the other worker), then a job whose last worker dies (it fails, within the stated time).
Results read back through the API equal ``fluxprobe probe`` / ``image`` / ``render`` on the
daemon's own copy of the same dataset; no credential appears in the job records, the
logs, the provenance or the results.
"""

from __future__ import annotations

import io
import json
import logging
import math
import os
import secrets
import time

import numpy as np
import pytest
from cluster_helpers import (
    can_hide_dirs,
    start_moto,
    start_scheduler,
    start_worker,
    wait_gone,
    wait_registered,
    wait_scheduler,
)
from server_helpers import ThreadServer, make_tokens, wait_until

from fluxprobe.cli.main import main
from fluxprobe.client.http import Client

pytest.importorskip("s3fs")

BUCKET = "fluxprobe-jobs"
SECRET = "s3cr3t-" + secrets.token_hex(12)  # moto accepts any key; it must leak nowhere
KEY_ID = "AKIA" + secrets.token_hex(8).upper()
NO_WORKER_S = 4.0  # dask_no_worker_timeout_s of the daemon below
GRACE_S = 12.0  # its cancel_grace_s (a loaded 2-core VM: a pixel can take seconds)
TONE_HZ, DC_CPS, EXPOSURE_S = 2000.0, 200_000.0, 0.05
FREQS = "1234.5,1251,50003.3"


class _Records(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.DEBUG)
        self.lines: list[str] = []

    def emit(self, record) -> None:
        self.lines.append(self.format(record))


@pytest.fixture(scope="module")
def remote(tmp_path_factory):
    """moto + scheduler + two isolated workers + a daemon sending them its jobs."""
    hide = can_hide_dirs()
    base = tmp_path_factory.mktemp("remote")
    data = base / "daemon-data"
    data.mkdir()
    creds = {
        "AWS_ACCESS_KEY_ID": KEY_ID,
        "AWS_SECRET_ACCESS_KEY": SECRET,
        "AWS_DEFAULT_REGION": "us-east-1",
    }
    procs = []
    saved = {k: os.environ.get(k) for k in creds}
    records = _Records()
    logging.getLogger().addHandler(records)
    old_level = logging.getLogger().level
    logging.getLogger().setLevel(logging.INFO)
    logging.getLogger("httpx").setLevel(logging.WARNING)
    try:
        # the scheduler and the workers start while moto does (the workers retry until the
        # scheduler listens): on a loaded 2-core VM each takes seconds to import
        sched, addr = start_scheduler(base / "scheduler", {}, wait=False)
        procs.append(sched)
        workers = [
            start_worker(
                f"w{i}", base / f"w{i}", addr, creds, hide=[data] if hide else None, wait=False
            )
            for i in (1, 2)
        ]
        procs += workers
        moto, endpoint = start_moto(base / "moto")
        procs.append(moto)
        os.environ.update(creds)  # the daemon's environment (credentials never in settings)
        import s3fs

        s3fs.S3FileSystem(endpoint_url=endpoint).mkdir(BUCKET)
        wait_scheduler(sched)
        for w in workers:
            wait_registered(w)
        tokens = make_tokens(data)
        with ThreadServer(
            data,
            dask_scheduler_address=addr,
            job_store_url=f"s3://{BUCKET}/lab",
            job_store_options={"endpoint_url": endpoint},
            dask_no_worker_timeout_s=NO_WORKER_S,
            cancel_grace_s=GRACE_S,
            max_running_jobs=2,
        ) as srv:
            srv.tokens, srv.endpoint, srv.addr, srv.hidden = tokens, endpoint, addr, hide
            srv.workers, srv.records, srv.procs, srv.base = workers, records, procs, base
            with Client(srv.url, tokens["operator"]) as op:
                sc = op.wait_scan(op.scan(3, 3, 0.005, pattern="serpentine").id, timeout_s=120)
            assert sc.state == "complete", sc
            srv.scan = sc.dataset_id
            yield srv
    finally:
        for p in reversed(procs):
            p.terminate()  # all at once, then each waited for
        for p in reversed(procs):
            p.stop()
        logging.getLogger().removeHandler(records)
        logging.getLogger().setLevel(old_level)
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _scheduler_client(remote):
    from distributed import Client as DaskClient

    return DaskClient(remote.addr, timeout=10)


def _fs(remote):
    import s3fs

    return s3fs.S3FileSystem(endpoint_url=remote.endpoint, use_listings_cache=False)


def _cli(capsys, *args) -> None:
    capsys.readouterr()
    code = main([str(a) for a in args])
    assert code == 0, (args, capsys.readouterr().err)


def _store(remote, ds_id):
    return remote.settings.data_dir / "datasets" / f"{ds_id}.zarr"


def _same(job: dict, cli: dict) -> None:
    """Identical frequencies; dc, amplitudes and phases equal to float round-off."""
    assert job["n_timestamps"] == cli["n_timestamps"]
    assert job["dc"] == pytest.approx(cli["dc"], rel=1e-12)
    assert [c["frequency"] for c in job["components"]] == [
        c["frequency"] for c in cli["components"]
    ]
    for a, b in zip(job["components"], cli["components"]):
        assert a["amplitude"] == pytest.approx(b["amplitude"], rel=1e-9, abs=1e-6)
        assert abs(math.remainder(a["phase"] - b["phase"], 2 * math.pi)) < 1e-9


def test_the_workers_share_nothing_with_the_daemon(remote):
    """Each worker runs in its own dir and sees an empty data dir where the daemon's is."""
    assert (remote.settings.data_dir / "fluxprobe.db").is_file()  # the daemon's view
    with _scheduler_client(remote) as c:
        seen = c.run(os.listdir, str(remote.settings.data_dir))
        cwd = c.run(os.getcwd)
        home = c.run(os.path.expanduser, "~")
    assert len(seen) == 2
    if not remote.hidden:
        pytest.skip("unshare -m / tmpfs mounts not permitted here: the data dir stays visible")
    assert all(v == [] for v in seen.values()), seen
    assert sorted(cwd.values()) == sorted(str(w.home) for w in remote.workers)
    assert sorted(home.values()) == sorted(str(w.home) for w in remote.workers)


def test_upload_then_probe_job_equals_the_cli(remote, tmp_path, capsys):
    from fluxprobe.probing.simulate import scene_from_dict, simulate

    scene = scene_from_dict(
        {
            "name": "one-tone",
            "exposure_s": EXPOSURE_S,
            "resolution_s": 4e-12,
            "seed": 7,
            "sources": [
                {
                    "type": "sinusoids",
                    "dc_cps": DC_CPS,
                    "tones": [{"frequency_hz": TONE_HZ, "amplitude_cps": 1.2e5, "phase_rad": 0.5}],
                }
            ],
        }
    )
    stream = simulate(scene)
    npy = tmp_path / "tone.npy"
    np.save(npy, stream.ticks.astype(np.int64))
    with Client(remote.url, remote.tokens["analyst"]) as an:
        ds = an.upload_dataset(npy, resolution_s="4e-12", exposure_s=EXPOSURE_S)
        j = an.wait_job(an.submit_job(ds.id, bands=["1000:3000:4"]).id, timeout_s=120)
    assert j.state == "done", j.error
    assert j.progress == 1.0
    out = tmp_path / "cli.json"
    _cli(capsys, "probe", _store(remote, ds.id), "--band", "1000:3000:4", "-o", out, "-q")
    _same(j.result, json.loads(out.read_text()))
    top = max(j.result["components"], key=lambda c: c["amplitude"])
    assert abs(top["frequency"] - TONE_HZ) <= 2.0  # the simulator's tone
    # the input went to the store staged (never a path); one committed attempt, served
    fs = _fs(remote)
    assert fs.glob(f"{BUCKET}/lab/inputs/{ds.id}/*/STAGED")
    assert len(fs.glob(f"{BUCKET}/lab/jobs/{j.id}/*/COMMITTED")) == 1
    from fluxprobe.storage.results import read_results

    prov = read_results(remote.settings.data_dir / "results" / j.result_store).provenance
    assert prov["job_id"] == j.id and prov["input"].startswith(f"s3://{BUCKET}/lab/inputs/")


def test_scan_image_render_chain_equals_the_cli(remote, tmp_path, capsys):
    from fluxprobe.storage.image import open_image

    freqs = [float(f) for f in FREQS.split(",")]
    with Client(remote.url, remote.tokens["analyst"]) as an:
        ij = an.wait_job(
            an.submit_job(remote.scan, kind="image", frequencies_hz=freqs).id, timeout_s=120
        )
        assert ij.state == "done", ij.error
        rj = an.wait_job(
            an.submit_render(ij.id, "2e3", n_frames=6, start_s="0.0005").id, timeout_s=120
        )
        assert rj.state == "done", rj.error
        npy = np.load(io.BytesIO(an.result_file(rj.id, "frames.npy")))
        gif = an.result_file(rj.id, "video.gif")
    store = _store(remote, remote.scan)
    _cli(capsys, "image", store, "-o", tmp_path / "cli.zarr", "--frequencies", FREQS)
    _cli(
        capsys, "render", tmp_path / "cli.zarr", "--fps", "2e3", "--frames", "6",
        "--start", "0.0005", "-o", tmp_path / "cli.npy",
    )  # fmt: skip
    mine = open_image(remote.settings.data_dir / "results" / ij.result_store)
    cli = open_image(tmp_path / "cli.zarr")
    assert np.array_equal(mine.frequencies, cli.frequencies)
    assert np.allclose(mine.dc, cli.dc, rtol=1e-12, atol=0)
    assert np.allclose(mine.coefficients(), cli.coefficients(), rtol=1e-9, atol=1e-9)
    want = np.load(tmp_path / "cli.npy")
    assert npy.shape == want.shape == (6, 3, 3)
    assert np.allclose(npy, want, rtol=1e-9, atol=1e-6)
    assert gif[:6] in (b"GIF87a", b"GIF89a")
    assert rj.result["images"] == [f"{ij.id}.zarr"]
    # the render read the image job's committed store where its job left it
    assert len(_fs(remote).glob(f"{BUCKET}/lab/jobs/{ij.id}/*/COMMITTED")) == 1


def _long_image_job(an, remote, n: int):
    """An image job of ``n`` frequencies by the direct engine: ~n/500 s on one thread,
    progress after every pixel of the 3 x 3 scan."""
    freqs = np.linspace(10.0, 1e6, n).tolist()
    return an.submit_job(remote.scan, kind="image", frequencies_hz=freqs, engine="direct"), freqs


def test_progress_moves_and_cancel_stops_a_remote_job(remote):
    with Client(remote.url, remote.tokens["analyst"]) as an:
        j, _ = _long_image_job(an, remote, 5000)
        seen = wait_until(
            lambda: (p := an.job(j.id).progress) > 0 and p, 60, "progress from the worker"
        )
        assert 0 < seen < 1
        t0 = time.monotonic()
        an.cancel_job(j.id)
        done = an.wait_job(j.id, timeout_s=30, poll_s=0.05)
        took = time.monotonic() - t0
    assert done.state == "cancelled", (done.state, done.error)
    # the worker saw the Event and stopped at its next pixel (not the daemon giving up)
    assert done.error == "cancelled by the user", done.error
    assert took < GRACE_S, took
    assert not (remote.settings.data_dir / "results" / f"{j.id}.json").exists()
    wait_until(lambda: not _fs(remote).glob(f"{BUCKET}/lab/jobs/{j.id}/*"), 30, "attempts removed")
    # the worker is free again: the next job runs and finishes
    with _scheduler_client(remote) as c:
        wait_until(lambda: not any(c.processing().values()), 60, "the workers to be idle")


def test_a_killed_worker_reruns_on_the_other_and_then_none_left_fails(remote, tmp_path, capsys):
    with Client(remote.url, remote.tokens["analyst"]) as an, _scheduler_client(remote) as c:
        j, freqs = _long_image_job(an, remote, 1500)
        wait_until(lambda: an.job(j.id).progress > 0, 60, "the job to start on a worker")
        busy = [w for w, keys in c.processing().items() if j.id in keys]
        assert len(busy) == 1, c.processing()
        pids = c.run(os.getpid, workers=busy)
        victim = next(w for w in remote.workers if w.pid == pids[busy[0]])
        victim.kill()
        done = an.wait_job(j.id, timeout_s=120)
        assert done.state == "done", (done.state, done.error)
        assert done.progress == 1.0
        # the same answer as the command line; only the winning attempt is left
        ff = ",".join(repr(f) for f in freqs)
        _cli(
            capsys, "image", _store(remote, remote.scan), "-o", tmp_path / "cli.zarr",
            "--frequencies", ff, "--engine", "direct",
        )  # fmt: skip
        from fluxprobe.storage.image import open_image

        mine = open_image(remote.settings.data_dir / "results" / done.result_store)
        cli = open_image(tmp_path / "cli.zarr")
        assert np.allclose(mine.coefficients(), cli.coefficients(), rtol=1e-9, atol=1e-9)
        assert len(_fs(remote).glob(f"{BUCKET}/lab/jobs/{j.id}/*")) == 1
        assert any("was lost; it runs again on" in line for line in remote.records.lines)
        # the last worker dies mid-job: the job fails with the reason, never stays running
        survivor = next(w for w in remote.workers if w is not victim)
        j2, _ = _long_image_job(an, remote, 1500)
        wait_until(lambda: an.job(j2.id).progress > 0, 60, "the job to start")
        survivor.kill()
        t0 = time.monotonic()
        gone = an.wait_job(j2.id, timeout_s=NO_WORKER_S + 10, poll_s=0.1)
        took = time.monotonic() - t0
    assert gone.state == "failed", gone
    assert gone.error.startswith("WorkerLost: no Dask worker for 4 s"), gone.error
    assert took < NO_WORKER_S + 5.0, took  # + the scheduler's notice and the 1 s checks
    assert not (remote.settings.data_dir / "results" / f"{j2.id}.json").exists()
    wait_until(lambda: not _fs(remote).glob(f"{BUCKET}/lab/jobs/{j2.id}/*"), 30, "cleaned")


def test_a_worker_of_another_version_is_refused(remote):
    """A worker whose fluxprobe differs (here: an older dist-info first on its path) is
    retired with one line naming it and the difference."""
    meta = remote.base / "old-wheel" / "fluxprobe-0.0.1.dist-info"
    meta.mkdir(parents=True)
    (meta / "METADATA").write_text("Metadata-Version: 2.1\nName: fluxprobe\nVersion: 0.0.1\n")
    w = start_worker("old", remote.base / "w-old", remote.addr, {"PYTHONPATH": str(meta.parent)})
    remote.procs.append(w)
    wait_gone(w, 15)
    lines = [ln for ln in remote.records.lines if "refused Dask worker" in ln]
    assert lines and "fluxprobe 0.0.1 there" in lines[-1], lines


def test_credentials_appear_in_no_record_log_or_result(remote):
    """The secret key is in the processes' environments only."""
    data = remote.settings.data_dir
    places = [p for p in data.rglob("*") if p.is_file()]
    places += [p.log_path for p in remote.procs]
    assert len(places) > 20
    for p in places:
        assert SECRET.encode() not in p.read_bytes(), p
        assert KEY_ID.encode() not in p.read_bytes(), p
    text = "\n".join(remote.records.lines)
    assert remote.records.lines and SECRET not in text and KEY_ID not in text
    fs = _fs(remote)
    for key in fs.find(f"{BUCKET}/lab"):
        if key.endswith((".json", "COMMITTED", "STAGED")):
            assert SECRET.encode() not in fs.cat(key), key
    with Client(remote.url, remote.tokens["admin"]) as ad:
        listing = json.dumps([j.model_dump() for j in ad.history(100)])
    assert SECRET not in listing and KEY_ID not in listing
