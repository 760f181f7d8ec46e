"""Uploads (``POST /api/v1/datasets``) against a real daemon over real HTTP multipart.

Ground truth: the simulator's analytic tone (frequency, amplitude) for the ``.npy`` stream;
for the real PTU file, its photon count read by two independent readers
(``/work/shared/data/real/README.md``: 77,883) and the sync rate its header records
(4,999,960 Hz: T3 times are ``nsync·P + dtime·R`` with P = 1/SyncRate, so the pulse train is
periodic at exactly that rate in the file's time base).
"""

from __future__ import annotations

import asyncio
import json
from pathlib import Path

import numpy as np
import pytest
from server_helpers import ThreadServer, make_tokens

from fluxprobe.client.http import AsyncClient, Client
from fluxprobe.errors import InputError, NotFound, PayloadTooLarge, PermissionDenied

REAL = Path("/work/shared/data/real")
PTU = REAL / "hydraharp_v20_t3.ptu"  # 431 kB, 77,883 photons, sync 4,999,960 Hz
LIMIT = 1_000_000  # bytes; the PTU fits, 1.2 MB does not

TONE_HZ, TONE_CPS, DC_CPS, EXPOSURE_S = 2000.0, 120_000.0, 200_000.0, 0.05


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    data = tmp_path_factory.mktemp("upload-daemon")
    tokens = make_tokens(data)
    with ThreadServer(data, max_upload_bytes=LIMIT, devices_enabled=False) as srv:
        srv.tokens = tokens
        yield srv


@pytest.fixture(scope="module")
def clients(lab):
    cs = {name: Client(lab.url, tok) for name, tok in lab.tokens.items()}
    yield cs
    for c in cs.values():
        c.close()


@pytest.fixture(scope="module")
def tone_npy(tmp_path_factory):
    """A simulated one-tone stream (seed fixed) as a .npy of int64 ticks."""
    from fluxprobe.probing.simulate import scene_from_dict, simulate

    scene = scene_from_dict(
        {
            "name": "one-tone",
            "exposure_s": EXPOSURE_S,
            "resolution_s": 4e-12,
            "seed": 11,
            "sources": [
                {
                    "type": "sinusoids",
                    "dc_cps": DC_CPS,
                    "tones": [
                        {"frequency_hz": TONE_HZ, "amplitude_cps": TONE_CPS, "phase_rad": 0.5}
                    ],
                }
            ],
        }
    )
    stream = simulate(scene)
    path = tmp_path_factory.mktemp("npy") / "tone.npy"
    np.save(path, stream.ticks.astype(np.int64))
    return path, stream


def _stored(lab) -> tuple[set, list, list]:
    """(dataset ids the API lists, store dirs on disk, spooled upload files)."""
    with Client(lab.url, lab.tokens["admin"]) as c:
        ids = {d.id for d in c.datasets()}
    root = lab.settings.data_dir
    return (
        ids,
        sorted(p.name for p in (root / "datasets").iterdir()),
        list((root / "uploads").iterdir()),
    )


def _cli(capsys, lab, token: str, *argv: str) -> tuple[int, str, str]:
    from fluxprobe.cli.main import main

    code = main([*argv, "--server", lab.url, "--token", lab.tokens[token]])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_npy_upload_by_cli_then_band_job_finds_the_tone(lab, clients, tone_npy, capsys, tmp_path):
    path, stream = tone_npy
    code, out, err = _cli(
        capsys,
        lab,
        "analyst",
        "datasets",
        "upload",
        str(path),
        "--resolution",
        "4e-12",
        "--exposure",
        str(EXPOSURE_S),
    )
    assert code == 0, err
    ds_id = out.split()[0]
    ds = clients["analyst"].dataset(ds_id)
    assert ds.kind == "acquisition" and ds.origin == "upload" and ds.filename == "tone.npy"
    assert ds.owner == "analyst" and ds.complete and ds.source_id is None
    assert ds.n_records == stream.n and ds.resolution_s == 4e-12
    assert ds.exposure_s == pytest.approx(EXPOSURE_S)
    assert np.array_equal(clients["analyst"].ticks(ds_id), stream.ticks)  # stored exactly

    result = tmp_path / "RESULT.json"
    code, out, err = _cli(
        capsys,
        lab,
        "analyst",
        "jobs",
        "submit",
        ds_id,
        "--band",
        "1000:3000:4",
        "--wait",
        "-q",
        "-o",
        str(result),
    )
    assert code == 0, err
    res = json.loads(result.read_text())
    assert res["n_timestamps"] == stream.n
    assert res["dc"] == pytest.approx(stream.n / EXPOSURE_S)
    top = max(res["components"], key=lambda c: c["amplitude"])
    assert abs(top["frequency"] - TONE_HZ) <= 2.0
    # 2|p_f| has a standard deviation below sqrt(N)/W (Prop. 3): 5 sigma, < 1e-6 false failures
    assert abs(top["amplitude"] - TONE_CPS) < 5 * np.sqrt(stream.n) / EXPOSURE_S


def test_real_ptu_upload_then_job_finds_the_sync_rate(lab, clients):
    an = clients["analyst"]
    ds = asyncio.run(_async_upload(lab.url, lab.tokens["analyst"], PTU))
    assert ds.origin == "upload" and ds.filename == PTU.name and ds.n_records == 77_883
    assert ds.exposure_s == pytest.approx(10.0, abs=0.01)
    job = an.submit_job(ds.id, bands=["4999000:5001000@0.5"])  # a 0.5 s window: 1/W = 2 Hz
    job = an.wait_job(job.id, timeout_s=120)
    assert job.state == "done", job.error
    assert job.result["n_timestamps"] == 77_883
    top = max(job.result["components"], key=lambda c: c["amplitude"])
    assert abs(top["frequency"] - 4_999_960.0) < 1.0
    assert job.result["dc"] == pytest.approx(77_883 / ds.exposure_s)


async def _async_upload(url: str, token: str, path: Path):
    async with AsyncClient(url, token) as c:
        return await c.upload_dataset(path)


def test_npy_without_resolution_is_422_with_one_line(lab, clients, tone_npy):
    before = _stored(lab)
    with pytest.raises(InputError) as e:
        clients["analyst"].upload_dataset(tone_npy[0])
    assert e.value.status_code == 422
    assert str(e.value) == "tone.npy: a .npy file needs resolution_s (the tick length, seconds)"
    assert _stored(lab) == before


def test_garbage_ptu_and_bad_ticks_are_refused_and_nothing_is_stored(lab, clients, tmp_path):
    before = _stored(lab)
    garbage = tmp_path / "broken.ptu"
    garbage.write_bytes(b"PQTTTR\x00\x001.0.00\x00\x00" + bytes(range(256)) * 8)
    with pytest.raises(InputError) as e:
        clients["operator"].upload_dataset(garbage)
    assert e.value.status_code == 422 and "broken.ptu" in str(e.value)
    assert "\n" not in str(e.value) and str(tmp_path) not in str(e.value)
    unsorted = tmp_path / "unsorted.npy"
    np.save(unsorted, np.array([5, 9, 7], np.int64))
    with pytest.raises(InputError, match="index 2 follows 9"):
        clients["analyst"].upload_dataset(unsorted, resolution_s=1e-12)
    text = tmp_path / "notes.txt"
    text.write_text("hello")
    with pytest.raises(InputError, match="unsupported file type '.txt', and its content"):
        clients["analyst"].upload_dataset(text)
    assert _stored(lab) == before


def test_over_the_limit_is_413_and_nothing_is_stored(lab, clients, tmp_path):
    before = _stored(lab)
    big = tmp_path / "big.npy"
    np.save(big, np.arange(150_000, dtype=np.int64))  # 1.2 MB > LIMIT
    with pytest.raises(PayloadTooLarge) as e:  # Content-Length declared: refused up front
        clients["analyst"].upload_dataset(big, resolution_s=1e-12)
    assert e.value.status_code == 413 and str(LIMIT) in str(e.value)

    def chunked():  # no Content-Length: the limit is enforced while the body streams
        yield (
            b'--xyz\r\nContent-Disposition: form-data; name="resolution_s"\r\n\r\n1e-12\r\n'
            b'--xyz\r\nContent-Disposition: form-data; name="file"; filename="big.npy"\r\n'
            b"Content-Type: application/octet-stream\r\n\r\n"
        )
        data = big.read_bytes()
        for a in range(0, len(data), 64 * 1024):
            yield data[a : a + 64 * 1024]
        yield b"\r\n--xyz--\r\n"

    r = lab.http.post(
        lab.url + "/api/v1/datasets",
        content=chunked(),
        headers={
            "Authorization": f"Bearer {lab.tokens['analyst']}",
            "Content-Type": "multipart/form-data; boundary=xyz",
        },
    )
    assert r.status_code == 413 and r.json()["error"] == "PayloadTooLarge", r.text
    assert _stored(lab) == before


def test_an_analysts_upload_is_theirs_to_delete(lab, clients, tmp_path):
    an, an2 = clients["analyst"], clients["analyst2"]
    small = tmp_path / "mine.npy"
    np.save(small, np.arange(0, 10_000, 7, dtype=np.int64))
    ds = an.upload_dataset(small, resolution_s="1e-9")
    assert ds.owner == "analyst" and ds.n_records == 1429
    with pytest.raises(PermissionDenied) as e:
        an2.delete_dataset(ds.id)
    assert e.value.status_code == 403
    assert an2.dataset(ds.id).owner == "analyst"  # still there
    an.delete_dataset(ds.id)
    with pytest.raises(NotFound):
        an.dataset(ds.id)
    assert not (lab.settings.data_dir / "datasets" / f"{ds.id}.zarr").exists()


def test_upload_is_in_the_openapi_with_its_errors(lab):
    op = lab.http.get(lab.url + "/openapi.json").json()["paths"]["/api/v1/datasets"]["post"]
    assert op["operationId"] == "upload_dataset"
    form = op["requestBody"]["content"]["multipart/form-data"]["schema"]
    assert form["properties"]["file"]["format"] == "binary" and form["required"] == ["file"]
    assert {"201", "413", "422"} <= set(op["responses"])


def test_windowed_band_with_too_few_photons_is_422_at_submission(lab, clients):
    """A 2 ms window of the real PTU holds ~16 photons at its mean rate (77,883 in 10 s);
    a CFAR threshold below the dc needs 39 (−4 ln α, α = 1/#freqs of 1 kHz–1 MHz): the
    daemon refuses the job when it is submitted, with the CLI's one line."""
    an = clients["analyst"]
    ds = asyncio.run(_async_upload(lab.url, lab.tokens["analyst"], PTU))
    with pytest.raises(InputError) as e:
        an.submit_job(ds.id, bands=["0:1000", "1000:1e6@0.002"])
    assert e.value.status_code == 422
    msg = str(e.value)
    assert msg.startswith("band 1000:1e+06@0.002: its 0.002 s window holds about 15.6 photons")
    assert "\n" not in msg and "window of at least" in msg
