"""``fluxprobe image --fmax``: the pooled discovery of the shared set (issue 23 item 2) on a
simulated 4×3 fan scan store at 50 ms per pixel (the case that used to miss the blades and
report the laser's second harmonic as a fundamental).  Truth: the fan lab's analytic blade
rate and laser repetition rate; fixed seed.
"""

import sys
from pathlib import Path

import zarr

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "probing"))
from imaging_sim import fan_scan, write_scan  # noqa: E402


def test_image_fmax_finds_blades_and_laser_from_the_whole_scan(tmp_path, capsys):
    from fluxprobe.cli.main import main

    scan = fan_scan(nx=4, ny=3, dwell_s=0.05, seed=0)
    write_scan(tmp_path / "s.zarr", scan)
    code = main(["image", str(tmp_path / "s.zarr"), "-o", str(tmp_path / "i.zarr"),
                 "--fmax", "1e9"])  # fmt: skip
    out = capsys.readouterr()
    assert code == 0, out.err
    g = zarr.open_group(str(tmp_path / "i.zarr"), mode="r")
    laser, blades = g.attrs["fundamentals_hz"]
    w = scan.dwell_s
    assert abs(blades - scan.lab.blade_hz) < 0.05 / w  # measured 0.034 Hz = 0.002/W
    assert abs(laser - scan.lab.laser_hz) * 750 < 0.1 / w
    plan = g.attrs["plan"]
    assert plan["discovery"]["method"] == "pooled"
    assert [f["pass"] for f in plan["discovery"]["fundamentals"]] == ["slow", "coarse"]
    # the joint refinement used the pixels the pooled pass found the blade comb in
    blade_rec = [r for r in plan["joint_refinement"] if r["before_hz"] < 1e3][0]
    comb = plan["discovery"]["fundamentals"][0]["comb_pixels"]
    assert comb and set(blade_rec["pixels"]) & set(comb)


def test_image_discovery_choice_is_checked(tmp_path, capsys):
    from fluxprobe.cli.main import main

    scan = fan_scan(nx=2, ny=1, dwell_s=0.01, seed=0)
    write_scan(tmp_path / "s.zarr", scan)
    try:
        code = main(["image", str(tmp_path / "s.zarr"), "-o", str(tmp_path / "i.zarr"),
                     "--fmax", "1e9", "--discovery", "nope"])  # fmt: skip
    except SystemExit as exc:  # argparse: one usage line, exit 2
        code = exc.code
    assert code == 2
    assert "invalid choice" in capsys.readouterr().err
