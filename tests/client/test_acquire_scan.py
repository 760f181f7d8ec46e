"""``fluxprobe acquire`` and ``fluxprobe scan`` end to end on the simulated lab (issue 5)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from fluxprobe.drivers.sim_lab import LabPhotonSource
from fluxprobe.probing.simulate.lab import lab_scene
from fluxprobe.storage import open_acquisition, open_scan

ROOT = Path(__file__).resolve().parents[2]
MS = 250_000_000


def _cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("FLUXPROBE_DEBUG", None)
    return subprocess.run(
        [sys.executable, "-m", "fluxprobe.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
        env=env,
    )


def _one_line_error(res: subprocess.CompletedProcess) -> str:
    assert res.returncode != 0
    err = res.stderr.strip()
    assert "Traceback" not in res.stderr and len(err.splitlines()) == 1, res.stderr
    return err


READER = textwrap.dedent("""
    import sys, time, numpy as np
    from fluxprobe.storage import open_acquisition
    path = sys.argv[1]
    deadline = time.monotonic() + 60
    while True:
        try:
            r = open_acquisition(path); break
        except Exception:
            if time.monotonic() > deadline: raise
            time.sleep(0.02)
    seen, polls, prev = 0, 0, None
    while True:
        r.refresh(); polls += 1
        n = r.n_records
        assert n >= seen, (n, seen)
        if n:
            head = r.read_ticks(0, min(n, 1000))
            if prev is not None: assert np.array_equal(prev, head[:prev.size])
            prev = head
            assert np.all(np.diff(r.read_ticks(max(0, n - 5000), n)) >= 0)
        seen = n
        if r.complete: break
        time.sleep(0.05)
    print(seen, polls)
""")


def test_acquire_one_second_at_1_mcps_loses_nothing_while_read(tmp_path):
    scene = tmp_path / "dc.json"
    scene.write_text(
        json.dumps(
            {
                "name": "dc1M",
                "exposure_s": 1.0,
                "seed": 42,
                "sources": [{"type": "dc", "rate_cps": 1e6}],
            }
        )
    )
    store = tmp_path / "run.zarr"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    reader = subprocess.Popen(
        [sys.executable, "-c", READER, str(store)],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    res = _cli(
        "acquire",
        "--exposure",
        "1",
        "--scene",
        str(scene),
        "--flush-interval",
        "0.2",
        "--output",
        str(store),
    )
    out, err = reader.communicate(timeout=60)
    assert res.returncode == 0, res.stderr
    assert reader.returncode == 0, err
    seen, polls = (int(v) for v in out.split())
    r = open_acquisition(store)
    assert r.complete and r.attrs["n_lost_records"] == 0
    assert r.exposure_ticks == 1000 * MS
    # the simulator's own photons, generated independently of the USB path
    expect, _ = LabPhotonSource(lab_scene(str(scene))).photons(0, 1000 * MS)
    got = r.read_ticks()
    assert got.size == expect.size == seen and polls > 3
    assert np.array_equal(got, expect)
    assert "complete" in res.stdout and str(expect.size) in res.stdout


def test_acquire_fan_records_lab_markers_and_probe_reads_the_store(tmp_path):
    store = tmp_path / "tones.zarr"
    res = _cli("acquire", "--exposure", "0.1", "--scene", "tones", "--fast", "--output", str(store))
    assert res.returncode == 0, res.stderr
    out = tmp_path / "r.json"
    res = _cli("probe", str(store), "--band", "1000:1400", "--quiet", "--output", str(out))
    assert res.returncode == 0, res.stderr
    comps = json.loads(out.read_text())["components"]
    assert any(abs(c["frequency"] - 1234.5) < 2 for c in comps), comps

    fan = tmp_path / "fan.zarr"
    res = _cli("acquire", "--exposure", "0.05", "--fast", "--position", "2,1", "--output", str(fan))
    assert res.returncode == 0, res.stderr
    r = open_acquisition(fan)
    mt, mb = r.read_markers()
    blade = mb != 4  # bit 4: the laser sync, divided to 10 kHz
    assert 9 <= np.count_nonzero(blade) <= 12 and set(mb[blade].tolist()) <= {1, 2}  # 216/s
    assert abs(np.count_nonzero(~blade) - 500) <= 1
    assert r.attrs["position_deg"] == [2.0, 1.0] and r.attrs["scene"]["lab"] == "fan"


def test_scan_16x16_fan_shows_the_scene(tmp_path):
    store = tmp_path / "scan.zarr"
    res = _cli(
        "scan", "--nx", "16", "--ny", "16", "--dwell", "0.01", "--fast", "--output", str(store)
    )
    assert res.returncode == 0, res.stderr
    rd = open_scan(store)
    assert rd.complete and rd.pixels_done == 256
    img = rd.to_image(rd.counts)
    lab = lab_scene("fan")
    expected = rd.to_image(np.array([lab.mean_detected_cps(x, y) for x, y in rd.positions]))
    corr = np.corrcoef(img.ravel(), expected.ravel())[0, 1]
    assert corr > 0.9, corr
    _save_png(img, expected, Path("/tmp/fluxprobe_fan_scan16.png"))
    # probe one pixel of the scan store (the --pixel path of storage.open_input)
    out = tmp_path / "p.json"
    i = int(np.argmax(rd.counts))
    res = _cli(
        "probe",
        str(store),
        "--pixel",
        str(i),
        "--band",
        "100:2000",
        "--quiet",
        "--output",
        str(out),
    )
    assert res.returncode == 0, res.stderr
    dc = json.loads(out.read_text())["dc"]
    assert dc == pytest.approx(rd.counts[i] / 0.01, rel=1e-6)


def _save_png(img, expected, path):
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except Exception:  # pragma: no cover - matplotlib is a dependency
        return
    fig, ax = plt.subplots(1, 2, figsize=(8, 3.5))
    ax[0].imshow(img, origin="lower")
    ax[0].set_title("fan scan: counts per pixel")
    ax[1].imshow(expected, origin="lower")
    ax[1].set_title("lab scene: expected rate")
    fig.savefig(path, dpi=80)
    plt.close(fig)


def test_scan_serial_timeout_keeps_pixels_and_resumes(tmp_path):
    cfg = tmp_path / "faulty.json"
    cfg.write_text(json.dumps({"faults": {"galvo_silent_after_moves": 10}}))
    store = tmp_path / "s.zarr"
    args = [
        "scan",
        "--nx",
        "4",
        "--ny",
        "4",
        "--dwell",
        "0.002",
        "--fast",
        "--pattern",
        "serpentine",
        "--output",
        str(store),
    ]
    res = _cli(*args, "--config", str(cfg))
    err = _one_line_error(res)
    assert "serial timeout at pixel 10" in err and "--resume" in err
    rd = open_scan(store)
    assert not rd.complete and rd.pixels_done == 10
    assert any(e["kind"] == "serial_timeout" for e in rd.attrs["events"])
    assert "exists" in _one_line_error(_cli(*args))
    res = _cli(*args, "--resume")
    assert res.returncode == 0, res.stderr
    rd = open_scan(store)
    assert rd.complete and rd.pixels_done == 16
    # resumed pixels are the same as a fresh scan's (deterministic lab)
    fresh = tmp_path / "f.zarr"
    assert _cli(*args[:-1], str(fresh)).returncode == 0
    fr = open_scan(fresh)
    assert np.array_equal(fr.counts, rd.counts)
    for i in range(16):  # marker records survive the fault and the resume, per pixel
        for a, b in zip(fr.pixel_markers(i), rd.pixel_markers(i)):
            assert np.array_equal(a, b)
    assert rd.pixel_start_ns(9) < rd.pixel_start_ns(10)  # the resumed pixel started later


def test_acquire_usb_disconnect_keeps_what_was_received(tmp_path):
    cfg = tmp_path / "unplug.yaml"
    cfg.write_text("faults:\n  usb_disconnect_after_records: 20000\n")
    store = tmp_path / "a.zarr"
    res = _cli(
        "acquire",
        "--exposure",
        "1",
        "--fast",
        "--scene",
        "tones",
        "--config",
        str(cfg),
        "--output",
        str(store),
    )
    err = _one_line_error(res)
    assert "usb disconnect" in err and "incomplete" in err
    r = open_acquisition(store)
    assert not r.complete
    assert 15000 < r.n_records <= 20000
    assert any(e["kind"] == "usb_disconnect" for e in r.events)


@pytest.mark.parametrize(
    "args,match",
    [
        (["acquire", "--exposure", "0.0005", "-o", "X.zarr"], "whole number of milliseconds"),
        (["acquire", "--exposure", "1", "--scene", "nope", "-o", "X.zarr"], "unknown scene"),
        (["acquire", "--exposure", "1", "--position", "1", "-o", "X.zarr"], "--position"),
        (["scan", "--nx", "0", "--ny", "2", "--dwell", "0.01", "-o", "X.zarr"], "--nx"),
        (
            [
                "scan",
                "--nx",
                "2",
                "--ny",
                "2",
                "--dwell",
                "0.01",
                "--x-range",
                "a,b",
                "-o",
                "X.zarr",
            ],
            "--x-range",
        ),
        (
            [
                "scan",
                "--nx",
                "2",
                "--ny",
                "2",
                "--dwell",
                "0.01",
                "--x-range=-30,30",
                "--fast",
                "-o",
                "X.zarr",
            ],
            "beyond the limits",
        ),
        (["acquire", "--exposure", "1", "--config", "CFG", "-o", "X.zarr"], "unknown section"),
    ],
)
def test_bad_input_is_one_line(tmp_path, args, match, capsys, monkeypatch):
    """In-process (``main``, as ``python -m fluxprobe.cli`` calls it): a refused input never
    gets far enough to need a process of its own, which cost ~0.6 s of CPU per case."""
    from fluxprobe.cli.main import main

    cfg = tmp_path / "cfg.json"
    cfg.write_text(json.dumps({"tdcs": {}}))
    args = [str(cfg) if a == "CFG" else (str(tmp_path / a) if a == "X.zarr" else a) for a in args]
    monkeypatch.delenv("FLUXPROBE_DEBUG", raising=False)
    capsys.readouterr()
    try:
        code = main(args)
    except SystemExit as exc:  # argparse's refusals
        code = exc.code
    err = _one_line_error(subprocess.CompletedProcess(args, code, "", capsys.readouterr().err))
    assert match in err, err
    assert not (tmp_path / "X.zarr").exists()
