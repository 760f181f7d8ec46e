"""Help texts that state the project's lists and defaults are generated from them.

The bench's ``--scene`` help names every scene of :func:`research.bench_truth.cases`; the
``--max-frequencies`` help of each command states the one default cap that the command
line uses and the daemon's settings take by default; building the parser stays light.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from fluxprobe.cli.main import build_parser


def _help(capsys, *argv) -> str:
    with pytest.raises(SystemExit) as e:
        build_parser().parse_args([*argv, "--help"])
    assert e.value.code == 0
    return " ".join(capsys.readouterr().out.split())


def test_bench_scene_help_lists_every_scene(capsys):
    from fluxprobe.research.bench_truth import cases

    names = [c.name for c in cases()]
    assert {"telegraph", "drift_1f", "tones", "pulse_train"} <= set(names)
    text = _help(capsys, "bench")
    assert f"only this scene (repeatable): {', '.join(names)}" in text


@pytest.mark.parametrize("command", ["probe", "image", "nlos", "demo"])
def test_max_frequencies_help_states_the_shared_default(capsys, command):
    from fluxprobe.server.settings import Settings
    from fluxprobe.storage.pipeline import DEFAULT_MAX_FREQUENCIES

    assert Settings().max_frequencies == DEFAULT_MAX_FREQUENCIES == 10**10
    assert "(default 1e10" in _help(capsys, command)


def test_building_the_parser_imports_no_numerics():
    code = (
        "import sys; from fluxprobe.cli.main import build_parser; build_parser(); "
        "print([m for m in ('numpy', 'zarr', 'fluxprobe.storage', 'fluxprobe.probing') "
        "if m in sys.modules])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
