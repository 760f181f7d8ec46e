"""Job kinds ``image`` and ``render`` through the real daemon (issue 12, item 8): an image
job equals ``fluxprobe image`` on the same scan, a render job's frames equal ``fluxprobe
render``'s ``.npy``, its GIF downloads, and malformed requests get 422 with one line.

The daemon runs the simulated ``tones`` lab (400 kcps dc with tones at 1234.5 Hz, 1251 Hz
and 50003.3 Hz); the scan is 3 x 3 pixels of 5 ms (~2000 photons each).
"""

from __future__ import annotations

import io

import numpy as np
import pytest
from server_helpers import ThreadServer, make_tokens

from fluxprobe.cli.main import main
from fluxprobe.client.http import Client

FREQS = "1234.5,1251,50003.3"
DC_TRUTH = 400e3  # photons/s, the tones scene


@pytest.fixture(scope="module")
def ilab(tmp_path_factory):
    data = tmp_path_factory.mktemp("daemon")
    tokens = make_tokens(data)
    with ThreadServer(data) as srv:
        with Client(srv.url, tokens["operator"]) as op:
            sc = op.wait_scan(op.scan(3, 3, 0.005, pattern="serpentine").id, timeout_s=120)
            acq = op.wait_acquisition(op.acquire(exposure_s=0.005).id, timeout_s=120)
        assert sc.state == "complete" and acq.state == "complete", (sc, acq)
        srv.tokens, srv.scan, srv.acq = tokens, sc.dataset_id, acq.dataset_id
        yield srv


def _cli(capsys, *args) -> list[str]:
    capsys.readouterr()
    code = main([str(a) for a in args])
    cap = capsys.readouterr()
    assert code == 0, (args, cap.err)
    return cap.out.strip().splitlines()


def _remote(lab, who="analyst"):
    return ["--server", lab.url, "--token", lab.tokens[who]]


def test_image_and_render_jobs_equal_the_cli(ilab, tmp_path, capsys):
    from fluxprobe.storage.image import open_image

    store = ilab.settings.data_dir / "datasets" / f"{ilab.scan}.zarr"
    # the daemon: `jobs submit SCAN --image ... --wait`, then `--render` on that job
    out = _cli(
        capsys, "jobs", "submit", ilab.scan, "--image", "--frequencies", FREQS, "--wait",
        "-q", "-o", tmp_path / "image.json", *_remote(ilab),
    )  # fmt: skip
    image_job = out[-1].split()[0]
    out = _cli(
        capsys, "jobs", "submit", image_job, "--render", "--fps", "2e3", "--frames", "6",
        "--start", "0.0005", "--wait", "-q", "-o", tmp_path / "job.npy", *_remote(ilab),
    )  # fmt: skip
    render_job = out[-1].split()[0]
    # the command line on the same scan store
    _cli(capsys, "image", store, "-o", tmp_path / "cli.zarr", "--frequencies", FREQS)
    _cli(
        capsys, "render", tmp_path / "cli.zarr", "--fps", "2e3", "--frames", "6",
        "--start", "0.0005", "-o", tmp_path / "cli.npy",
    )  # fmt: skip
    with Client(ilab.url, ilab.tokens["analyst"]) as an:
        ij, rj = an.job(image_job), an.job(render_job)
        assert ij.state == rj.state == "done" and ij.progress == rj.progress == 1.0
        assert ij.kind == "image" and rj.kind == "render" and rj.source_job_id == image_job
        assert rj.dataset_id == ilab.scan
        gif = an.result_file(render_job, "video.gif")
        npy = np.load(io.BytesIO(an.result_file(render_job, "frames.npy")))
    # the image store: same arrays within round-off, owned by the job in its provenance
    mine = open_image(ilab.settings.data_dir / "results" / ij.result_store)
    cli = open_image(tmp_path / "cli.zarr")
    assert (mine.nx, mine.ny) == (cli.nx, cli.ny) == (3, 3)
    assert np.array_equal(mine.frequencies, cli.frequencies)
    assert np.allclose(mine.dc, cli.dc, rtol=1e-12, atol=0)
    assert np.allclose(mine.coefficients(), cli.coefficients(), rtol=1e-9, atol=1e-9)
    assert mine.attrs["provenance"]["job"]["job_id"] == image_job
    assert mine.attrs["provenance"]["job"]["user"] == "analyst"
    assert ij.result["nx"] == 3 and ij.result["n_frequencies"] == 3
    # ground truth: the scene's dc (9 pixels x ~2000 photons: 0.75 % noise)
    assert float(np.mean(mine.dc)) == pytest.approx(DC_TRUTH, rel=0.05)
    # the render: the CLI's frames within round-off, as downloaded both ways
    frames, want = np.load(tmp_path / "job.npy"), np.load(tmp_path / "cli.npy")
    assert frames.shape == want.shape == (6, 3, 3)
    assert np.allclose(frames, want, rtol=1e-9, atol=1e-6)
    assert np.array_equal(frames, npy)
    assert rj.result["shape"] == [6, 3, 3] and rj.result["files"] == ["frames.npy", "video.gif"]
    assert rj.result["times_s"][1] == pytest.approx(0.0005 + 1 / 2e3)
    from PIL import Image

    im = Image.open(io.BytesIO(gif))
    assert im.format == "GIF" and im.n_frames == 6 and im.size == (24, 24)
    # frames of 1/fps whose starts are --step apart: the CLI's loop, the same function
    with Client(ilab.url, ilab.tokens["analyst2"]) as an2:
        j = an2.wait_job(
            an2.submit_render(image_job, "1e4", n_frames=3, step_s="0.001").id, timeout_s=120
        )
        assert j.state == "done", j.error
        stepped = np.load(io.BytesIO(an2.result_file(j.id, "frames.npy")))
    _cli(
        capsys, "render", tmp_path / "cli.zarr", "--fps", "1e4", "--frames", "3",
        "--step", "0.001", "-o", tmp_path / "step.npy",
    )  # fmt: skip
    assert np.allclose(stepped, np.load(tmp_path / "step.npy"), rtol=1e-9, atol=1e-6)


def test_bad_image_and_render_requests_get_422_with_one_line(ilab, capsys):
    from fluxprobe.errors import InputError, LimitExceeded, NotFound

    with Client(ilab.url, ilab.tokens["analyst"]) as an:
        probe = an.wait_job(an.submit_job(ilab.acq, bands=["1000:1400"]).id, timeout_s=120)
        assert probe.state == "done", probe.error
        cases = [
            (dict(dataset_id=ilab.acq, kind="image", frequencies_hz=[1e3]), "need a scan"),
            (dict(dataset_id=ilab.scan, kind="image"), "needs frequencies_hz"),
            (
                dict(dataset_id=ilab.scan, kind="image", frequencies_hz=[1e3], fps=10),
                "fps is not a field of image jobs",
            ),
            (dict(dataset_id=ilab.scan, kind="image", frequencies_hz=[1e12]), "Nyquist"),
            (dict(dataset_id=None, kind="render", image_job_id=probe.id, fps=1), "image job"),
            (dict(dataset_id=None, kind="render", image_job_id=probe.id), "needs fps"),
            (dict(dataset_id=ilab.scan, bands=["0:1e3"], fps=1), "fps is not a field of probe"),
        ]
        for kw, match in cases:
            with pytest.raises(InputError, match=match) as e:
                an.submit_job(**kw)
            assert e.value.status_code == 422 and "\n" not in str(e.value)
        with pytest.raises(NotFound):
            an.submit_render("job_nonexistent", 10)
        img = an.wait_job(
            an.submit_job(ilab.scan, kind="image", frequencies_hz=[1234.5]).id, timeout_s=120
        )
        with pytest.raises(InputError, match="has no fundamental"):
            an.submit_render(img.id, 1e3, method="histogram")
        with pytest.raises(LimitExceeded, match="fewer frames or a smaller scale") as e:
            an.submit_render(img.id, 1e6, n_frames=10_000, scale=64)
        assert e.value.status_code == 422 and e.value.estimate["n_pixels"] == 9
        with pytest.raises(InputError, match="only render jobs have files"):
            an.result_file(probe.id)
        r = an._http.post("/jobs", json={"kind": "render", "image_job_id": probe.id, "fps": -1})
        assert r.status_code == 422 and r.json()["error"] == "InputError"
    # the command line says it in one line, non-zero
    capsys.readouterr()
    code = main(["jobs", "submit", ilab.acq, "--image", "--frequencies", "1e3", *_remote(ilab)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code != 0 and len(err) == 1 and "need a scan" in err[0]
    code = main(["jobs", "submit", ilab.scan, "--fps", "10", *_remote(ilab)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code != 0 and len(err) == 1 and "needs --image or --render" in err[0]


def test_result_files_need_a_token_and_a_known_name(ilab):
    """Results are readable by every analyst (as ``GET /jobs/{id}`` is), never without a
    token; only the render job's two files are served."""
    import httpx

    from fluxprobe.errors import NotFound

    with Client(ilab.url, ilab.tokens["analyst"]) as an:
        img = an.wait_job(
            an.submit_job(ilab.scan, kind="image", frequencies_hz=[1234.5]).id, timeout_s=120
        )
        assert img.state == "done", img.error
        ren = an.wait_job(an.submit_render(img.id, 100, n_frames=2).id, timeout_s=120)
        assert ren.state == "done", ren.error
        with pytest.raises(NotFound):
            an.result_file(ren.id, "..%2Ffluxprobe.db")
        with pytest.raises(NotFound):
            an.result_file(ren.id, "other.txt")
    import asyncio

    from fluxprobe.client.http import AsyncClient

    async def fetch():
        async with AsyncClient(ilab.url, ilab.tokens["analyst2"]) as ac:
            j = await ac.submit_render(img.id, "50", n_frames=2)
            j = await ac.wait_job(j.id, timeout_s=60)
            return j, await ac.result_file(j.id, "frames.npy")

    j2, raw = asyncio.run(fetch())
    assert j2.state == "done" and np.load(io.BytesIO(raw)).shape == (2, 3, 3)
    url = f"{ilab.url}/api/v1/results/{ren.id}/files/video.gif"
    assert httpx.get(url).status_code == 401
    r = httpx.get(url, headers={"Authorization": f"Bearer {ilab.tokens['analyst2']}"})
    assert r.status_code == 200 and r.headers["content-type"] == "image/gif"
    assert r.content[:4] == b"GIF8"


def test_a_running_image_job_cancels_between_pixels(ilab):
    """9 pixels x 5000 frequencies by the direct engine take ~10 s: cancelled while
    running, the job stops at its next pixel and leaves no result."""
    from server_helpers import wait_until

    freqs = np.linspace(10.0, 1e6, 5000).tolist()
    with Client(ilab.url, ilab.tokens["analyst"]) as an:
        j = an.submit_job(ilab.scan, kind="image", frequencies_hz=freqs, engine="direct")
        wait_until(lambda: an.job(j.id).progress > 0, 60, "the image job to probe a pixel")
        an.cancel_job(j.id)
        done = an.wait_job(j.id, timeout_s=30)
    assert done.state == "cancelled", (done.state, done.error)
    assert 0 < done.progress < 1
    assert not (ilab.settings.data_dir / "results" / f"{j.id}.json").exists()


def test_render_job_offers_what_fluxprobe_render_offers(ilab, tmp_path, capsys):
    """Several rates (a sheet), a zoom in time, tone mapping, RGB from three image jobs with
    gains, the histogram baseline: each render job's files equal, byte for byte, what
    ``fluxprobe render`` writes from the same image store (one function renders both)."""
    results = ilab.settings.data_dir / "results"
    with Client(ilab.url, ilab.tokens["analyst"]) as an:
        img = an.wait_job(
            an.submit_job(ilab.scan, kind="image", fundamentals_hz=[1234.5],
                          harmonic_max_hz=[3000.0], cross_orders=0).id, timeout_s=120,
        )  # fmt: skip
        assert img.state == "done", img.error
        store = results / f"{img.id}.zarr"
        # the daemon: `jobs submit IMAGE_JOB --render ...` with render's options
        cases = {
            "sheet": (["--fps", "1e3,1e4", "--start", "0,0.001", "--frames", "3", "--norm",
                       "99", "--gamma", "1", "--cmap", "viridis", "--scale", "4"], ".png"),
            "zoom": (["--zoom", "1e2:1e4", "--frames", "3", "--method", "histogram",
                      "--bin", "1e-5"], ".gif"),
            "rgb": (["--rgb", img.id, img.id, img.id, "--gains", "1,0.75,0.4", "--fps", "2e3",
                     "--frames", "2", "--no-scale-bar"], ".gif"),
        }  # fmt: skip
        for name, (opts, suffix) in cases.items():
            out = _cli(
                capsys, "jobs", "submit", img.id, "--render", *opts, "--wait", "-q",
                "-o", tmp_path / f"job_{name}{suffix}", *_remote(ilab),
            )  # fmt: skip
            job = an.job(out[-1].split()[0])
            assert job.state == "done", job.error
            (tmp_path / f"job_{name}.npy").write_bytes(an.result_file(job.id, "frames.npy"))
            # the command line on the daemon's image store (RGB: the same store thrice)
            cli = [str(store) if v == img.id else v for v in opts]
            for sfx in (suffix, ".npy"):
                _cli(capsys, "render", store, *cli, "-o", tmp_path / f"cli_{name}{sfx}")
            for sfx in (suffix, ".npy"):
                a = (tmp_path / f"job_{name}{sfx}").read_bytes()
                assert a == (tmp_path / f"cli_{name}{sfx}").read_bytes(), (name, sfx)
        shapes = {n: np.load(tmp_path / f"job_{n}.npy").shape for n in cases}
    assert shapes == {"sheet": (2, 3, 3, 3), "zoom": (3, 3, 3), "rgb": (2, 3, 3, 3)}
    rgb = np.load(tmp_path / "job_rgb.npy")
    assert np.allclose(rgb[..., 1], 0.75 * rgb[..., 0]) and np.allclose(
        rgb[..., 2], 0.4 * rgb[..., 0]
    )


def test_daemon_scan_takes_a_filter_through_the_lab(ilab):
    """The scan body's filter reaches the store through :func:`fluxprobe.lab.run_scan`; a
    colour filter on a scene without colours (the tones lab) is a 422 with one line."""
    import zarr

    from fluxprobe.errors import InputError

    with Client(ilab.url, ilab.tokens["operator"]) as op:
        with pytest.raises(InputError, match="no colour data") as e:
            op.scan(2, 1, 0.005, filter="red")
        assert e.value.status_code == 422
        sc = op.wait_scan(op.scan(2, 1, 0.005, filter="none").id, timeout_s=120)
        assert sc.state == "complete", sc
    g = zarr.open_group(
        str(ilab.settings.data_dir / "datasets" / f"{sc.dataset_id}.zarr"), mode="r"
    )
    assert g.attrs["filter"] == "none"
