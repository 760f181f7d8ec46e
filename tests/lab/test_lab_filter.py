"""``Lab.use_filter``: one check of the filter's name (``probing.simulate.lab.filter_name``),
the simulated scene's refusals mapped to :class:`InputError` with the scene's message."""

from __future__ import annotations

import pytest

from fluxprobe.errors import InputError, SceneError
from fluxprobe.lab import Lab
from fluxprobe.probing.simulate.lab import FILTERS, filter_name, lab_scene


def test_filter_names_are_checked_once_for_scenes_and_real_devices():
    assert [filter_name(f) for f in (None, *FILTERS)] == ["none", *FILTERS]
    with pytest.raises(SceneError, match="unknown filter 'cyan': one of none, red"):
        filter_name("cyan")
    scene = lab_scene("tones")
    with pytest.raises(SceneError, match="unknown filter 'cyan'"):
        scene.set_filter("cyan")
    with pytest.raises(SceneError, match="no colour data"):
        scene.set_filter("red")
    lab = Lab({"lab_scene": "fan"}, need_galvo=False)
    try:
        lab.use_filter("green")
        assert lab.filter == lab.scene.filter == "green"
        with pytest.raises(InputError, match="unknown filter 'cyan'"):
            lab.use_filter("cyan")
        assert lab.filter == lab.scene.filter == "green"  # a refusal changes nothing
        lab.use_filter(None)
        assert lab.filter == lab.scene.filter == "none"
        lab.scene = None  # real devices: the name alone is checked, then recorded
        lab.use_filter("blue")
        assert lab.filter == "blue"
        with pytest.raises(InputError, match="unknown filter 'cyan'"):
            lab.use_filter("cyan")
        assert lab.filter == "blue"
    finally:
        lab.close()
    lab = Lab({"lab_scene": "tones"}, need_galvo=False)
    try:
        with pytest.raises(InputError, match="no colour data"):
            lab.use_filter("red")
        assert lab.filter == lab.scene.filter == "none"
    finally:
        lab.close()
