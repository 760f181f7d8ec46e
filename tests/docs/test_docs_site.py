"""The documentation site: its examples run, its generated reference is complete, and the
README stays a front page whose Quick start is the site's.

The site itself is built by CI (`mkdocs build --strict` in `.ci/run`); these tests check
what the build generates and what the pages promise, in seconds.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
DOCS = REPO / "docs"


def _hooks():
    pytest.importorskip("mkdocs")
    spec = importlib.util.spec_from_file_location("mkdocs_hooks", REPO / "scripts/mkdocs_hooks.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _block(page: Path, title: str) -> str:
    text = page.read_text(encoding="utf-8")
    m = re.search(rf'```python title="{re.escape(title)}"\n(.*?)\n```', text, re.S)
    assert m, f"no python block titled {title} in {page}"
    return m.group(1)


def test_python_tutorial_example_finds_the_scenes_tones(tmp_path):
    """The tutorial's example runs as printed; ground truth is the scene it defines: each
    tone is found within 1/W (10 Hz) with its amplitude within 5 noise levels.  The noise
    level of an amplitude 2|p_f| is √(2N)/W; 5σ of a normal has a two-sided tail of 6·10⁻⁷
    (the seed is fixed, so the run is deterministic)."""
    code = _block(DOCS / "tutorials" / "python.md", "tones.py")
    script = tmp_path / "tones.py"
    script.write_text(code)
    run = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, timeout=300, cwd=tmp_path
    )
    assert run.returncode == 0, run.stderr
    lines = re.findall(r"^\s*([0-9.]+) Hz\s+([0-9.]+) photons/s\s+([-+0-9.]+) rad$",
                       run.stdout, re.M)  # fmt: skip
    found = [(float(f), float(a)) for f, a, _ in lines]
    n_photons = 400_000 * 0.1  # the scene's dc × exposure (the expected count)
    sigma = math.sqrt(2 * n_photons) / 0.1
    for f_true, a_true in ((1234.5, 150_000), (50003.3, 40_000)):
        near = [a for f, a in found if abs(f - f_true) <= 1 / 0.1]
        assert near, f"{f_true} Hz not found in {found}"
        assert abs(near[0] - a_true) <= 5 * sigma, (f_true, near[0], a_true, sigma)


def test_cli_reference_lists_every_command_and_option():
    """Walk the parser independently of the generator: every (sub)command has a heading
    and every option string appears in the generated page."""
    hooks = _hooks()
    page = hooks.cli_markdown()
    from fluxprobe.cli.main import build_parser

    def walk(parser, path):
        yield path, parser
        for a in parser._actions:
            if isinstance(a, argparse._SubParsersAction):
                for name, sub in a.choices.items():
                    yield from walk(sub, [*path, name])

    n = 0
    for path, parser in walk(build_parser(), ["fluxprobe"]):
        if len(path) > 1:
            assert f"`{' '.join(path)}`" in page, path
        for a in parser._actions:
            if isinstance(a, argparse._HelpAction) or a.help == argparse.SUPPRESS:
                continue
            for opt in a.option_strings:
                assert f"`{opt}" in page, (path, opt)
                n += 1
    assert n > 100  # the CLI has well over a hundred options; the walk saw them


def test_http_reference_lists_every_route_of_the_app():
    hooks = _hooks()
    doc = hooks.openapi_document()
    page = hooks.http_markdown(doc)
    ops = [(m.upper(), p) for p, item in doc["paths"].items() for m in item
           if m in ("get", "post", "put", "patch", "delete")]  # fmt: skip
    assert len(ops) >= 30
    for method, path in ops:
        assert f"`{method} {path}`" in page


def test_math_becomes_mathml_and_code_is_left_alone():
    hooks = _hooks()
    md = "A $p_f$ here.\n\n$$\\frac{1}{W}$$\n\n`$(cat op.tok)` and\n\n```\necho $HOME $PATH\n```\n"
    out = hooks.math_to_mathml(md)
    assert out.count("<math") == 2 and 'display="block"' in out
    assert "`$(cat op.tok)`" in out and "echo $HOME $PATH" in out


def _quick_start(text: str) -> list[str]:
    section = text.split("## Quick start", 1)[1] if "## Quick start" in text else text
    return re.findall(r"^python3 -m venv \.venv && .*$", section, re.M)


def test_readme_is_a_front_page_with_the_sites_quick_start():
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    assert len(readme.splitlines()) <= 150
    commands = _quick_start(readme)
    assert len(commands) == 2
    assert commands == _quick_start((DOCS / "getting-started.md").read_text(encoding="utf-8"))
    assert commands[0].endswith("fluxprobe demo --output demo-out")
    assert commands[1].endswith(".venv/bin/python -m pytest -q")
    # every relative link of the README points at a file of the checkout
    for target in re.findall(r"\]\(([^)#:]+)(?:#[^)]*)?\)", readme):
        assert (REPO / target).exists(), target
