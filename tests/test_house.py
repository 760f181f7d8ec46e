"""Functions of readable size (issue 21, item 5), checked on the AST of the source rooms.

Every function and method of ours (nested ones included) takes at most
:data:`MAX_PARAMETERS` parameters, not counting ``self``/``cls`` and counting keyword-only
ones, ``*args`` and ``**kwargs``; several belong together in a request or plan object
(``AdaptivePlan``, ``ScanRequest``, ``ImagePlan``, …).  None runs past :data:`MAX_LINES`
lines (``def`` to its last line, docstring included) unless its docstring says why, in a
sentence that starts with :data:`REASON` (for example ``Long by design: one argparse
declaration per option; splitting it would scatter the command's interface.``).  Command
line ``register`` functions get no blanket exception: the long ones state that reason.

Research code (benchmarks, the reconstruction bench, the paper's experiments) is not
checked: :data:`SKIP`.  :data:`KNOWN` lists the functions not yet cut to size; it may only
shrink (an entry that is now within bounds fails the test until it is removed).
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

ROOMS = ("fluxprobe", "probing", "storage", "drivers", "lab", "server", "client", "cli")
#: research code, moving to its own room (issue 21, item 3): not held to these bounds
SKIP = (
    "probing/bench.py",
    "probing/bench_reconstruction.py",
    "probing/bench_truth.py",
    "probing/experiments/",
)
MAX_PARAMETERS = 8
MAX_LINES = 80
REASON = "Long by design:"

#: functions not yet within bounds ("path::qualname"), at this branch's start 55 (35 with
#: more than 8 parameters, 38 over 80 lines; 31 now): may only shrink
KNOWN: set[str] = {
    # merged from main after this test was written (dead-time imaging, the shown flux)
    "probing/imaging/deadtime.py::_Plan.__init__",
    "probing/imaging/deadtime.py::compensate_pixels",
    "probing/display/lowband.py::show_low_band",
    "cli/commands/bench.py::run",
    "cli/plots.py::_draw_timescales",
    "cli/plots.py::plot_timescales",
    "probing/comb.py::comb_coefficients",
    "probing/components.py::_extract",
    "probing/components.py::_fit_cluster",
    "probing/components.py::_solve_lines",
    "probing/display/build.py::build_display",
    "probing/imaging/align.py::align_pixels",
    "probing/imaging/discover.py::pooled_spectrum",
    "probing/imaging/render.py::histogram_frames",
    "probing/nlos.py::reconstruct_video",
    "probing/nlos.py::sample_frames",
    "probing/scan.py::fluxrec",
    "server/jobs.py::JobRunner._run",
    "server/uploads.py::receive_upload",
    "storage/imaging.py::render_frames",
    "storage/ptu.py::read_ptu",
    "storage/ptu.py::write_ptu",
    "storage/rendering.py::parse_render",
    "storage/results.py::write_results",
    "storage/scan.py::ScanWriter.__init__",
    "storage/scan.py::ScanWriter.__init__.build",
}


def _n_parameters(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    a = fn.args
    names = [x.arg for x in (*a.posonlyargs, *a.args, *a.kwonlyargs)]
    if names and names[0] in ("self", "cls"):
        names = names[1:]
    return len(names) + (a.vararg is not None) + (a.kwarg is not None)


def _has_reason(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    """The docstring holds ``Long by design:`` followed by at least five words."""
    doc = ast.get_docstring(fn) or ""
    at = doc.find(REASON)
    return at >= 0 and len(doc[at + len(REASON) :].split()) >= 5


def violations(source: str, path: str = "<string>") -> dict[str, str]:
    """``{"path::qualname": what is wrong}`` for the functions of one module's source."""
    out: dict[str, str] = {}

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.ClassDef):
                visit(child, f"{prefix}{child.name}.")
            elif isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                name = f"{prefix}{child.name}"
                n = _n_parameters(child)
                lines = child.end_lineno - child.lineno + 1
                wrong = []
                if n > MAX_PARAMETERS:
                    wrong.append(f"{n} parameters (at most {MAX_PARAMETERS})")
                if lines > MAX_LINES and not _has_reason(child):
                    wrong.append(f"{lines} lines (at most {MAX_LINES} without {REASON!r})")
                if wrong:
                    out[f"{path}::{name}"] = f"line {child.lineno}: " + ", ".join(wrong)
                visit(child, f"{name}.")
            else:
                visit(child, prefix)

    visit(ast.parse(source, filename=path), "")
    return out


def _source_files():
    for room in ROOMS:
        base = ROOT / room
        for f in sorted(base.rglob("*.py")):
            rel = f.relative_to(ROOT).as_posix()
            if room == "fluxprobe" and f.parent != base:
                continue  # fluxprobe/ROOM are links to the rooms, walked on their own
            if not any(rel.startswith(s) for s in SKIP):
                yield rel, f


def house_violations() -> dict[str, str]:
    out: dict[str, str] = {}
    for rel, f in _source_files():
        out.update(violations(f.read_text(), rel))
    return out


def test_functions_take_few_parameters_and_stay_short():
    found = house_violations()
    new = {k: v for k, v in found.items() if k not in KNOWN}
    assert not new, "functions too long or with too many parameters:\n" + "\n".join(
        f"  {k} ({v})" for k, v in sorted(new.items())
    )


def test_known_exceptions_only_shrink():
    fixed = sorted(KNOWN - set(house_violations()))
    assert not fixed, "now within bounds, remove from KNOWN: " + ", ".join(fixed)


def test_the_check_can_fail():
    nine = "def f(a, b, c, d, e, f, g, h, *, i):\n    pass\n"
    assert violations(nine) == {"<string>::f": "line 1: 9 parameters (at most 8)"}
    method = "class C:\n    def m(self, a, b, c, d, e, f, g, h):\n        pass\n"
    assert violations(method) == {}  # self does not count
    star = "def f(a, b, c, d, e, f, g, *args, **kw):\n    pass\n"
    assert "9 parameters" in violations(star)["<string>::f"]
    body = "".join(f"    x{i} = {i}\n" for i in range(80))
    long_fn = f'def outer():\n    def inner():\n        """Short."""\n{body}'
    long_fn = long_fn.replace("\n    x", "\n        x")
    got = violations(long_fn)
    assert set(got) == {"<string>::outer", "<string>::outer.inner"}  # nested ones too
    why = f'def f():\n    """{REASON} one linear pipeline; splitting it scatters state."""\n{body}'
    assert violations(why) == {}
    terse = f'def f():\n    """{REASON} long."""\n{body}'
    assert "lines" in violations(terse)["<string>::f"]  # a reason, not just the words
    assert not violations(f"def f():\n{''.join(f'    x{i} = {i}' + chr(10) for i in range(79))}")


def test_the_house_walk_sees_the_rooms():
    files = dict(_source_files())
    assert "probing/adaptive.py" in files and "lab/scan.py" in files
    assert "fluxprobe/contract.py" in files
    assert not any(k.startswith("probing/experiments/") for k in files)
    assert len(files) > 100
