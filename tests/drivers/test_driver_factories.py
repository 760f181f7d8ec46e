"""Factories pick a backend from a config; the layering rules for drivers hold."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

from fluxprobe import drivers
from fluxprobe.drivers import (
    ArraySource,
    Galvo,
    SimulatedGalvo,
    SimulatedTdc,
    SimulatedTdcConfig,
    Tdc,
    connect_galvo,
    connect_tdc,
)
from fluxprobe.errors import DeviceError, InputError

ROOT = Path(__file__).resolve().parents[2]


def test_default_tdc_is_the_simulated_one() -> None:
    with connect_tdc({"rate_cps": 2e5, "paced": False, "seed": 3}) as tdc:
        assert isinstance(tdc, Tdc) and isinstance(tdc, SimulatedTdc)
        events, stats = tdc.acquire(0.05)
        assert stats.complete and abs(events.ticks.size - 1e4) < 5 * 100
    with connect_tdc() as tdc:
        assert tdc.device.paced  # the default is real time
    with connect_tdc(SimulatedTdcConfig(paced=False)) as tdc:
        assert not tdc.device.paced


def test_simulated_tdc_replays_a_given_source() -> None:
    ticks = np.array([10, 2_000_000, 300_000_000_000], np.int64)
    with connect_tdc({"kind": "simulated", "paced": False}, source=ArraySource(ticks)) as tdc:
        events, _ = tdc.acquire(2.0)
    assert events.ticks.tolist() == ticks.tolist()


@pytest.mark.parametrize(
    ("config", "match"),
    [
        ({"kind": "teleport"}, "kind"),
        ({"kind": "simulated", "rate_cps": -5}, "rate_cps"),
        ({"kind": "simulated", "colour": "red"}, "colour"),
        ({"kind": "phlib", "device_index": 9}, "device_index"),
        ("usb", "must be a mapping"),
    ],
)
def test_bad_tdc_config_is_one_line(config, match) -> None:
    with pytest.raises(InputError, match=match) as info:
        connect_tdc(config)
    assert "\n" not in str(info.value)


def test_source_only_for_simulated() -> None:
    with pytest.raises(InputError, match="photon source only applies"):
        connect_tdc({"kind": "phlib"}, source=ArraySource(np.array([1])))


def test_real_kinds_fail_cleanly_without_hardware(tmp_path, monkeypatch) -> None:
    monkeypatch.delenv("FLUXPROBE_PHLIB", raising=False)
    with pytest.raises(DeviceError, match="PHLib not found"):
        connect_tdc({"kind": "phlib", "library_path": str(tmp_path / "missing.so")})
    # no libusb backend, or no device with this id: either way one DeviceError
    with pytest.raises(DeviceError):
        connect_tdc({"kind": "usb", "vendor_id": 0xFFFE, "product_id": 0xFFFE})
    with pytest.raises(DeviceError, match="cannot open galvo port"):
        connect_galvo({"kind": "serial", "port": str(tmp_path / "ttyNONE")})


def test_default_galvo_is_the_simulated_one() -> None:
    seen = []
    with connect_galvo(listener=lambda x, y: seen.append((x, y))) as galvo:
        assert isinstance(galvo, Galvo) and isinstance(galvo, SimulatedGalvo)
        galvo.move_and_settle(1.0, 2.0, timeout_s=1.0)
        assert galvo.position() == (1.0, 2.0)
    with connect_galvo({"kind": "simulated", "limits_deg": (-1, 1, -1, 1)}) as galvo:
        with pytest.raises(InputError, match="beyond the limits"):
            galvo.move_to(2.0, 0.0)
    with pytest.raises(InputError, match="port"):
        connect_galvo({"kind": "serial"})


def _imports(path: Path) -> set[str]:
    try:
        tree = ast.parse(path.read_text(encoding="utf-8"))
    except (SyntaxError, UnicodeDecodeError):  # someone's half-written file: not ours to judge
        return set()
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module.split(".")[0])
    return out


# Which layers may import usb/serial and which of ours: tests/test_layering.py.


def test_public_surface() -> None:
    for name in drivers.__all__:
        assert hasattr(drivers, name), name
