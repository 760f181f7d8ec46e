"""Layering is visible and checked (DESIGN.md, STYLE 3).

Every import of every module of ours, absolute or relative, is resolved to the
``fluxprobe`` subpackage it names, and the arrows must point one way::

    root (fluxprobe/) <- probing <- storage, drivers <- lab <- server <- cli
                         probing <- research <- cli
    client -> root only;  usb / serial only in drivers

A single wrong import anywhere (a function-level ``from fluxprobe.server import …`` in
storage, a ``from ..client import …`` two levels up) fails the test with the file and line.
"""

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: checkout folder -> subpackage of ``fluxprobe`` (through the link fluxprobe/ROOM -> ../ROOM)
FOLDERS = {
    "fluxprobe": "",
    "probing": "probing",
    "storage": "storage",
    "drivers": "drivers",
    "lab": "lab",
    "research": "research",
    "server": "server",
    "client": "client",
    "cli": "cli",
}

#: what each layer may import of ours ("" is the root package)
ALLOWED = {
    "": {""},
    "probing": {"", "probing"},
    "storage": {"", "probing", "storage"},
    "drivers": {"", "probing", "drivers"},
    "lab": {"", "probing", "storage", "drivers", "lab"},
    "research": {"", "probing", "research"},
    "server": {"", "probing", "storage", "drivers", "lab", "server"},
    "client": {"", "client"},
    "cli": {"", "probing", "storage", "drivers", "lab", "research", "server", "client", "cli"},
}
ROOT_MODULES = {"errors", "contract", "contract_ws"}
HARDWARE_LIBS = {"usb", "serial"}


def _modules():
    """(path, layer, dotted module name) for every module of ours in the checkout."""
    for folder, layer in FOLDERS.items():
        base = ROOT / folder
        if not base.is_dir():
            continue
        for f in sorted(base.rglob("*.py")):
            rel = f.relative_to(base).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            name = ".".join(["fluxprobe", *([layer] if layer else []), *parts])
            yield f, layer, name, f.name == "__init__.py"


def _imports(path: Path, name: str, is_pkg: bool):
    """(line, absolute module) of every import in a file, relative ones resolved."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = name if is_pkg else name.rsplit(".", 1)[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            yield node.lineno, mod
            for a in node.names:  # ``from fluxprobe import server`` names a layer too
                yield node.lineno, f"{mod}.{a.name}"


def _layer_of(mod: str) -> str | None:
    parts = mod.split(".")
    if parts[0] != "fluxprobe":
        return None
    if len(parts) == 1 or parts[1] in ROOT_MODULES or parts[1] not in FOLDERS:
        return ""
    return parts[1]


def _violations():
    bad = []
    for path, layer, name, is_pkg in _modules():
        for line, mod in _imports(path, name, is_pkg):
            top = mod.split(".")[0]
            where = f"{path.relative_to(ROOT)}:{line}"
            if top in set(FOLDERS) - {"fluxprobe"}:
                bad.append(f"{where}: top-level import {mod!r} (use fluxprobe.{mod})")
            if top in HARDWARE_LIBS and layer != "drivers":
                bad.append(f"{where}: {layer or 'root'} imports {top!r} (drivers only)")
            target = _layer_of(mod)
            if target is not None and target not in ALLOWED[layer]:
                bad.append(f"{where}: {layer or 'root'} -> {target or 'root'} ({mod})")
    return bad


def test_dependencies_point_one_way():
    assert _violations() == []


def _import_graph(modules) -> dict[str, set[str]]:
    """Module → the modules of ours it imports (at the top or inside a function); an
    import of ``a.b.c`` counts as one of the longest module of that name that exists."""
    mods = {name: (path, is_pkg) for path, _layer, name, is_pkg in modules}
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for m, (path, is_pkg) in mods.items():
        for _line, imp in _imports(path, m, is_pkg):
            parts = imp.split(".")
            while parts and ".".join(parts) not in mods:
                parts.pop()
            t = ".".join(parts)
            if t and t != m and not m.startswith(t + "."):  # a package's own __init__: not
                graph[m].add(t)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_no_import_cycles_between_files():
    """No two files of ours import each other, directly or around a loop, counting the
    imports deferred into functions (DESIGN.md: a deferred import must not hide a cycle)."""
    assert _cycles(_import_graph(_modules())) == []


def test_the_cycle_check_can_fail(tmp_path):
    pkg = tmp_path / "fluxprobe"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from . import b\n")
    (pkg / "b.py").write_text("def f():\n    from .c import x\n")
    (pkg / "c.py").write_text("from fluxprobe.a import y\n")
    mods = [(pkg / f"{n}.py", "", f"fluxprobe.{n}", False) for n in "abc"]
    mods.append((pkg / "__init__.py", "", "fluxprobe", True))
    assert _cycles(_import_graph(mods)) == [["fluxprobe.a", "fluxprobe.b", "fluxprobe.c"]]


def test_the_checker_catches_relative_and_late_imports(tmp_path, monkeypatch):
    """The test above can fail: a relative import that climbs into a higher layer and a
    function-level absolute one are both reported."""
    fake = tmp_path / "storage"
    fake.mkdir()
    (fake / "__init__.py").write_text("")
    (fake / "bad.py").write_text(
        "from ..server import app\n"
        "def f():\n    from fluxprobe.lab import runs\n    import usb.core\n"
    )
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    found = "\n".join(_violations())
    assert "storage/bad.py:1: storage -> server" in found
    assert "storage/bad.py:3: storage -> lab" in found
    assert "storage/bad.py:4: storage imports 'usb'" in found


def _outside(code: str) -> subprocess.CompletedProcess:
    """Run Python from a folder outside the checkout (the installed package only)."""
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd="/", timeout=120
    )


def test_only_the_namespace_is_installed():
    code = (
        "import importlib.util as u, fluxprobe\n"
        "from fluxprobe import probe, fluxrec, Stream, FluxFunction, open_input\n"
        "import types\n"
        "assert isinstance(probe, types.FunctionType), probe\n"
        "assert callable(fluxrec) and callable(open_input)\n"
        "left = [m for m in ('probing', 'storage', 'drivers', 'server', 'client', 'cli', 'lab',"
        " 'research')"
        " if u.find_spec(m) is not None]\n"
        "print(left)"
    )
    p = _outside(code)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "[]"


@pytest.mark.parametrize("mod", ["probing", "storage", "drivers", "server", "client"])
def test_generic_top_level_names_do_not_import(mod):
    p = _outside(f"import {mod}")
    assert p.returncode != 0 and "ModuleNotFoundError" in p.stderr


def test_importing_the_root_client_and_probing_is_light():
    code = (
        "import sys, fluxprobe, fluxprobe.client, fluxprobe.contract, fluxprobe.probing; "
        "heavy = [m for m in ('fluxprobe.server', 'zarr', 'pyopencl', 'finufft', "
        "'distributed', 'fastapi') if m in sys.modules]; print(heavy)"
    )
    p = _outside(code)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "[]"


def test_loggers_are_named_under_fluxprobe():
    """Library modules log under ``fluxprobe.*`` (``getLogger(__name__)``); no module of
    ours names a logger of another library or a generic one."""
    bad = []
    for path, _layer, _name, _pkg in _modules():
        for node in ast.walk(ast.parse(path.read_text())):
            if (
                isinstance(node, ast.Call)
                and getattr(node.func, "attr", "") == "getLogger"
                and node.args
                and isinstance(node.args[0], ast.Constant)
            ):
                val = node.args[0].value
                if not (isinstance(val, str) and val.startswith("fluxprobe")) and val not in {
                    "distributed"
                }:
                    bad.append(f"{path.relative_to(ROOT)}:{node.lineno}: getLogger({val!r})")
    assert bad == []


# ------------------------------------------------------------------ imports inside functions
#: the comment a function-level import must carry, on its line or the line above
DEFERRED = re.compile(r"#\s*deferred:\s*\w")


def _undeclared_deferred_imports(modules) -> list[str]:
    """Every ``import`` inside a function that does not say why it is deferred.

    An import belongs at the top of its module; inside a function it is allowed only to
    defer an optional or heavy dependency (or, in the CLI, to keep ``--help`` fast), and it
    says so: ``import matplotlib.pyplot as plt  # deferred: heavy (matplotlib), plots only``
    (or the same comment alone on the line above, where the line would grow too long).
    """
    bad = set()
    for path, _layer, _name, _pkg in modules:
        src = path.read_text()
        lines = src.splitlines()
        for fn in ast.walk(ast.parse(src, filename=str(path))):
            if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for node in ast.walk(fn):
                if not isinstance(node, (ast.Import, ast.ImportFrom)):
                    continue
                own = lines[node.lineno - 1 : node.end_lineno]
                above = lines[node.lineno - 2].strip() if node.lineno > 1 else ""
                if any(DEFERRED.search(line) for line in own):
                    continue
                if above.startswith("#") and DEFERRED.search(above):
                    continue
                bad.add(f"{path.relative_to(ROOT)}:{node.lineno}: {lines[node.lineno - 1].strip()}")
    return sorted(bad)


def test_imports_inside_functions_say_why():
    """STYLE: imports at the top; a deferred one names the optional or heavy dependency it
    defers (issue 21 item 2), so a deferred import never just hides a cycle."""
    assert _undeclared_deferred_imports(_modules()) == []


def test_the_deferred_import_check_can_fail(tmp_path, monkeypatch):
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    f = tmp_path / "m.py"
    f.write_text(
        "import json\n"
        "def a():\n    from .b import x\n"
        "def b():\n    import finufft  # deferred: heavy (finufft)\n"
        "def c():\n    # deferred: heavy (matplotlib), plots only\n    import matplotlib\n"
        "def d():\n    def inner():\n        import zarr  # a comment, but no reason\n"
    )
    found = _undeclared_deferred_imports([(f, "", "fluxprobe.m", False)])
    assert [x.split(": ", 1)[0].rsplit(":", 1)[1] for x in found] == ["11", "3"]


# ------------------------------------------------------------------ docs/architecture.md
ARCHITECTURE = ROOT / "docs" / "architecture.md"
ROOMS_BEGIN = "<!-- rooms: written by `python tests/test_layering.py --write`; checked by it -->"
ROOMS_END = "<!-- /rooms -->"


def _floors() -> dict[str, int]:
    """Each room's floor: one above the highest room the contract lets it import."""
    floor: dict[str, int] = {}

    def of(room: str) -> int:
        if room not in floor:
            below = ALLOWED[room] - {room}
            floor[room] = 1 + max(map(of, below)) if below else 0
        return floor[room]

    for room in ALLOWED:
        of(room)
    return floor


def _arrows(modules) -> dict[str, set[str]]:
    """Room → the other rooms its modules import today (deferred imports included)."""
    out: dict[str, set[str]] = {layer: set() for layer in ALLOWED}
    for path, layer, name, is_pkg in modules:
        for _line, mod in _imports(path, name, is_pkg):
            target = _layer_of(mod)
            if target is not None and target != layer:
                out[layer].add(target)
    return out


def render_rooms(modules) -> str:
    """The rooms section of docs/architecture.md, from the contract and the import graph."""
    floors, arrows = _floors(), _arrows(modules)
    name = {r: r or "fluxprobe" for r in ALLOWED}
    place = {r: (floors[r], list(FOLDERS.values()).index(r)) for r in ALLOWED}
    order = sorted(ALLOWED, key=lambda r: (-place[r][0], place[r][1]))

    def names(rooms) -> str:
        return ", ".join(name[r] for r in sorted(rooms, key=place.get)) or "—"

    top = max(floors.values())
    out = [ROOMS_BEGIN, "", "```"]
    for f in range(top, -1, -1):
        out.append(f"floor {f}   " + "   ".join(name[r] for r in order if floors[r] == f))
    out += ["```", "", "| room | floor | may import (the contract) | imports today |"]
    out.append("|---|---|---|---|")
    for r in order:
        may = names(ALLOWED[r] - {r})
        out.append(f"| `{name[r]}` | {floors[r]} | {may} | {names(arrows[r])} |")
    out += ["", ROOMS_END]
    return "\n".join(out)


def _rooms_section(text: str) -> str:
    i, j = text.find(ROOMS_BEGIN), text.find(ROOMS_END)
    assert 0 <= i < j, f"{ARCHITECTURE.name} lost its markers {ROOMS_BEGIN!r} … {ROOMS_END!r}"
    return text[i : j + len(ROOMS_END)]


def test_architecture_shows_the_rooms_and_arrows_of_the_code():
    """docs/architecture.md's rooms, floors and arrows are the contract above and the imports
    measured now: an arrow the code lost, a new one, or a new room fails here."""
    want = render_rooms(list(_modules()))
    assert _rooms_section(ARCHITECTURE.read_text()) == want, (
        "docs/architecture.md differs from the code: run `python tests/test_layering.py --write`"
    )


def test_the_architecture_check_can_fail(tmp_path, monkeypatch):
    """A storage module that imports drivers adds the arrow storage → drivers."""
    (tmp_path / "storage").mkdir()
    (tmp_path / "storage" / "x.py").write_text("from fluxprobe.drivers import tdc\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    fake = render_rooms(list(_modules()))
    assert "| `storage` | 2 | fluxprobe, probing | drivers |" in fake
    assert fake != render_rooms([])


def _listed(heading: str) -> set[str]:
    """The names (``x.py``, ``sub/``) a ``## Inside ROOM/`` block of the doc lists."""
    text = ARCHITECTURE.read_text()
    block = text[text.index(heading) :].split("```", 2)[1]
    return {m.group(1) for m in re.finditer(r"^  (\S+(?:\.py|/))\s", block, re.M)}


@pytest.mark.parametrize("room", ["probing", "research"])
def test_architecture_lists_every_module_of(room):
    have = {f.name for f in (ROOT / room).glob("*.py") if f.name != "__init__.py"}
    have |= {d.name + "/" for d in (ROOT / room).iterdir() if d.is_dir() and d.name[0] != "_"}
    assert _listed(f"## Inside {room}/") == have


if __name__ == "__main__" and sys.argv[1:] == ["--write"]:
    text = ARCHITECTURE.read_text()
    ARCHITECTURE.write_text(text.replace(_rooms_section(text), render_rooms(list(_modules()))))
