"""Layering is visible and checked (STYLE 3): probing imports nothing of ours; the client
library does not load the server, zarr or pyopencl."""

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OURS = {"probing", "storage", "drivers", "server", "client"}


def _imports(pkg):
    out = set()
    for f in (ROOT / pkg).rglob("*.py"):
        tree = ast.parse(f.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                out |= {(f, a.name.split(".")[0]) for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                out.add((f, node.module.split(".")[0]))
    return out


def test_dependencies_point_one_way():
    allowed = {"probing": {"probing"}, "storage": {"probing", "storage"},
               "drivers": {"probing", "drivers"}}
    for pkg, ok in allowed.items():
        bad = {(str(f.relative_to(ROOT)), m) for f, m in _imports(pkg) if m in OURS - ok}
        assert not bad, bad
    # client library modules (not the CLI commands) never import server
    lib = [f for f in (ROOT / "client").glob("*.py") if f.name != "cli.py"]
    for f in lib:
        mods = {m for g, m in _imports("client") if g == f}
        assert "server" not in mods, f


def test_importing_the_client_and_probing_is_light():
    code = ("import sys, client, client.http, probing; "
            "heavy = [m for m in ('server', 'zarr', 'pyopencl', 'finufft', 'distributed') "
            "if m in sys.modules]; print(heavy)")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       cwd=ROOT, timeout=60)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "[]"
