"""The wheel and the sdist, built as a user builds them, and the wheel installed and run.

``python -m build`` on a fresh copy of the checkout (what a clone holds: a stale
``*.egg-info`` or ``build/`` of this working tree cannot leak in), ``twine check``, then the
wheel in a fresh venv, tried from a directory outside the checkout (``wheel_smoke.smoke``):
every module imports from the wheel, scan → image → render runs on the simulated lab, and
``fluxprobe serve`` answers /api/v1/health and the console at /.
"""

from __future__ import annotations

import sys
import tarfile
from pathlib import Path

import pytest

from tests.packaging import wheel_smoke as ws


def test_every_folder_of_python_files_is_in_the_wheel(dists):
    """Each .py file and each data file of every room of the checkout is in the wheel.

    Fails when a room (a top-level folder with .py files, or the console's) has no link in
    fluxprobe/, when a folder lacks its ``__init__.py`` (setuptools would skip it), or when a
    data file does not ship.
    """
    shipped = set(ws.wheel_files(dists["wheel"]))
    files = ws.clone_files()
    rooms = ws.shipped_rooms(files)
    rooms_wanted = {"fluxprobe", "probing", "storage", "drivers", "lab", "research", "server"}
    assert rooms_wanted | {"client", "cli"} <= set(rooms), rooms
    assert "web" in rooms
    missing = []
    for rel in files:
        top = rel.split("/", 1)[0]
        if top not in rooms or "/" not in rel or Path(ws.ROOT / rel).is_symlink():
            continue
        want = rooms[top] + "/" + rel.split("/", 1)[1]
        if want not in shipped:
            missing.append(rel)
    folders = sorted({str(Path(m).parent) for m in missing})
    assert not missing, (
        f"{len(missing)} files of the checkout are not in the wheel, in {folders}:\n"
        + "\n".join(missing[:40])
    )
    # and the wheel holds nothing but the package
    assert {n.split("/", 1)[0] for n in shipped} == {
        "fluxprobe",
        dists["wheel"].name.split("-")[0] + "-" + dists["wheel"].name.split("-")[1] + ".dist-info",
    }


def test_the_sdist_builds_the_same_wheel(dists):
    """The sdist holds the package's files (not links into a checkout) and its README."""
    with tarfile.open(dists["sdist"]) as t:
        members = {m.name.split("/", 1)[1]: m for m in t.getmembers() if "/" in m.name}
    assert "pyproject.toml" in members and "README.md" in members
    assert members["fluxprobe/storage/scan.py"].isfile()
    assert not [n for n, m in members.items() if m.issym()], "links in the sdist"
    for name in ws.wheel_files(dists["wheel"]):
        if name.startswith("fluxprobe/"):
            assert name in members, name


def test_twine_check(dists):
    p = ws.run([sys.executable, "-m", "twine", "check", "--strict", *dists.values()])
    assert p.returncode == 0, p.stdout + p.stderr
    assert p.stdout.count("PASSED") == 2, p.stdout


@pytest.mark.slow
def test_installed_wheel_runs_from_outside_the_checkout(dists, tmp_path):
    """Imports, scan → image → render, serve + console: the wheel alone, from /tmp."""
    venv = ws.venv_with_wheel(tmp_path / "venv", dists["wheel"], share_deps=True)
    work = tmp_path / "work"
    work.mkdir()
    times = ws.smoke(venv, work, dists["wheel"])
    assert set(times) == {"import", "scan_image_render", "serve"}
