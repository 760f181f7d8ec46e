"""The firmware ships in the wheel as data files, and nothing imports it as a module.

It imports MicroPython's ``machine``: as a module of ``fluxprobe.drivers`` it would break
``import fluxprobe.drivers`` or any package walk.  The wheel is built from the checkout
and unpacked; its ``fluxprobe`` tree is then walked and imported in a fresh interpreter
that has no ``machine`` module.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    src = tmp_path_factory.mktemp("src") / "tree"  # setuptools writes build/ into the tree
    skip = (".venv", ".git", "build", "dist", "*.egg-info", "__pycache__", ".hypothesis")
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(*skip))
    cmd = [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q"]
    p = subprocess.run(
        [*cmd, "-w", str(out), str(src)], capture_output=True, text=True, timeout=300
    )
    if p.returncode != 0:
        pytest.fail(f"building the wheel failed: {p.stderr[-2000:]}")
    (whl,) = out.glob("*.whl")
    return whl


def test_wheel_ships_the_firmware_as_data(wheel: Path, tmp_path: Path) -> None:
    names = set(zipfile.ZipFile(wheel).namelist())
    assert {"fluxprobe/drivers/firmware/main.py", "fluxprobe/drivers/firmware/galvo_hw.py"} <= names
    assert "fluxprobe/drivers/firmware/__init__.py" not in names
    zipfile.ZipFile(wheel).extractall(tmp_path)
    code = (
        "import pkgutil, importlib, sys, fluxprobe, fluxprobe.drivers as d\n"
        "mods = [m.name for m in pkgutil.walk_packages(fluxprobe.__path__, 'fluxprobe.')"
        " if m.name.startswith('fluxprobe.drivers')]\n"
        "for m in mods: importlib.import_module(m)\n"
        "assert 'machine' not in sys.modules\n"
        "print(sorted(p.name for p in d.firmware_dir().glob('*.py')))\n"
        "print([m for m in mods if 'firmware' in m])\n"
    )
    p = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120
    )
    assert p.returncode == 0, p.stderr
    assert p.stdout.split("\n")[:2] == ["['galvo_hw.py', 'main.py']", "[]"]
