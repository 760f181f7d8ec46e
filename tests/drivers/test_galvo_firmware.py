"""The reference firmware's pins: DAC codes for the commanded angles, marker pulses.

Ground truth is the analogue chain of docs/hardware.md written out here from its parts
(VREF 2.5 V, difference amplifier 16.0k/2.00k, GVS012 at 0.8 V/deg), not the firmware's
own conversion: a code c puts ``8 · (2.5 V · c / 65536 − 1.25 V)`` on the galvo input,
which the GVS012 reads as that voltage / 0.8 V per degree.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from firmware_harness import FIRMWARE_DIR, load_firmware
from galvo_exchanges import LIMITS

from fluxprobe.drivers import galvo_protocol as gp
from fluxprobe.storage import grid_positions

VREF_V, R1, R2, V_PER_DEG = 2.5, 2.00e3, 16.0e3, 0.8
LSB_DEG = (R2 / R1) * VREF_V / 65536 / V_PER_DEG  # 3.8e-4 deg


def volts_at_galvo(code: int) -> float:
    v_dac = VREF_V * code / 65536
    return (R2 / R1) * (v_dac - VREF_V / 2)  # difference amplifier against VREF/2


def angle_of(code: int) -> float:
    return volts_at_galvo(code) / V_PER_DEG


def test_transfer_endpoints_are_the_galvo_input_range() -> None:
    assert volts_at_galvo(0) == pytest.approx(-10.0)
    assert volts_at_galvo(65536) == pytest.approx(10.0)
    assert volts_at_galvo(32768) == 0.0


def test_dac_codes_match_the_commanded_angles() -> None:
    rng = np.random.default_rng(7)
    targets = [(0.0, 0.0), (10.0, -5.0), (-10.0, 5.0), (1.5, -2.0), (0.0002, -0.0002)]
    targets += [(float(x), float(y)) for x, y in rng.uniform([-10, -5], [10, 5], (40, 2))]
    with load_firmware(limits=LIMITS) as fw:
        cfg = fw.bus.spi_config[fw.hw.SPI_ID]
        assert (cfg["polarity"], cfg["phase"], cfg["firstbit"]) == (0, 1, 0)  # SPI mode 1, MSB
        for x, y in targets:
            line = gp.frame(gp.format_move(x, y))
            assert fw.request(line) == b"OK*04\n"
            t, ca, cb = fw.dac_outputs()[-1]
            sent = [float(v) for v in line.split(b"*")[0].split()[1:]]  # what went on the wire
            for code, want in ((ca, sent[0]), (cb, sent[1])):
                assert abs(angle_of(code) - want) <= LSB_DEG / 2 + 1e-12, (x, y, code)
                assert 0 <= code <= 65535


def test_both_axes_change_in_one_load() -> None:
    with load_firmware(limits=LIMITS) as fw:
        n0 = len(fw.dac_outputs())
        fw.request(gp.frame("MOVE 3.0000 -4.0000"))
        outs = fw.dac_outputs()[n0:]
        # one load per move: the first frame only fills buffer A, the second loads both
        assert len(outs) == 1
        assert (angle_of(outs[0][1]), angle_of(outs[0][2])) == pytest.approx((3, -4), abs=2e-4)


def test_full_scale_codes_clamp() -> None:
    with load_firmware(limits=(-12.5, 12.5, -12.5, 12.5)) as fw:
        fw.request(gp.frame("MOVE 12.5000 -12.5000"))
        _, ca, cb = fw.dac_outputs()[-1]
        assert (ca, cb) == (65535, 0)  # +12.5 deg needs code 65536: the top code is next


def test_limits_beyond_the_dac_are_refused_at_boot(monkeypatch) -> None:
    with load_firmware() as fw:
        monkeypatch.setattr(fw.hw, "LIMITS_DEG", (-13.0, 13.0, -10.0, 10.0))
        with pytest.raises(ValueError, match="beyond the DAC"):
            fw.hw.Board()


def _scan(fw, nx: int, ny: int, pattern: str) -> list[tuple[int, int, int]]:
    """Run a raster as the host does (MOVE, poll SETTLED? until 1); return per pixel the
    clock at its MOVE, at the SETTLED? reply that said 1, and the move's settle time."""
    pos = grid_positions(nx, ny, pattern, (-2.0, 2.0), (-1.0, 1.0))
    out = []
    for x, y in pos:
        t_move = fw.utime.now_us()
        assert fw.request(gp.frame(gp.format_move(x, y))) == b"OK*04\n"
        due = t_move + fw.controller.duration_us
        while fw.request(gp.frame("SETTLED?")) != b"1*31\n":
            fw.utime.advance(100)
        out.append((t_move, fw.utime.now_us(), due))
        fw.utime.advance(3000)  # the dwell
    return out


@pytest.mark.parametrize("pattern", ["raster", "serpentine"])
def test_a_marker_at_every_pixel_and_line_start(pattern: str) -> None:
    nx, ny = 4, 3
    with load_firmware(limits=LIMITS) as fw:
        times = _scan(fw, nx, ny, pattern)
        pulses = fw.marker_pulses()
        assert len(pulses) == nx * ny
        for i, ((t_move, t_reply, due), (t_pulse, bits)) in enumerate(zip(times, pulses)):
            assert bits & 1, f"pixel {i}: no pixel marker"
            assert bool(bits & 2) == (i % nx == 0), f"pixel {i}: line marker {bits & 2}"
            # after the move has settled, before the host hears "settled"
            assert due <= t_pulse <= t_reply, (i, t_move, due, t_pulse, t_reply)
        # pulses are MARKER_WIDTH_US long, on both pins alike
        for pin in (fw.hw.PIXEL_MARKER_PIN, fw.hw.LINE_MARKER_PIN):
            e = fw.bus.edges(pin)
            rise = [t for t, lv in e if lv == 1]
            fall = [t for t, lv in e[1:] if lv == 0]
            assert [b - a for a, b in zip(rise, fall)] == [fw.hw.MARKER_WIDTH_US] * len(rise)


def test_a_move_replaced_before_it_settles_marks_once() -> None:
    with load_firmware(limits=LIMITS) as fw:
        fw.request(gp.frame("MOVE 5.0000 0.0000"))
        fw.utime.advance(100)
        fw.request(gp.frame("MOVE 6.0000 1.0000"))
        fw.utime.advance(100_000)
        assert fw.request(gp.frame("SETTLED?")) == b"1*31\n"
        assert [b for _, b in fw.marker_pulses()] == [3]  # one pixel, which starts a line


def test_main_loop_frames_lines_from_uart_chunks() -> None:
    with load_firmware(limits=LIMITS) as fw:
        link = fw.board.link
        for chunk in (b"*ID", b"N?*56\nLIM?*77\r", b"\n", b"x" * 300, b"\nPOS?*73\n"):
            link.feed(chunk)
            fw.controller.run(link, keep_running=iter([True, False]).__next__)
        sent = bytes(link.sent).splitlines(keepends=True)
    assert sent == [
        b"FLUXGALVO,PICO-DAC8552,0001,1.0*22\n",
        b"-10.0000 10.0000 -5.0000 5.0000*20\n",
        # a line over 256 bytes is dropped, and its tail is a bad frame (as the simulator)
        b"ERR 1 checksum mismatch*5D\n",
        gp.frame("0.0000 0.0000"),
    ]


def test_a_dac_fault_is_err_5(monkeypatch) -> None:
    with load_firmware(limits=LIMITS) as fw:

        def broken(buf) -> None:
            raise OSError(5, "EIO")

        monkeypatch.setattr(fw.board.spi, "write", broken)
        assert fw.request(gp.frame("MOVE 1.0000 1.0000")).startswith(b"ERR 5 DAC write failed")
        assert fw.request(gp.frame("POS?")).startswith(b"ERR 5 DAC write failed")


def test_firmware_files_are_micropython_sized() -> None:
    # the Pico's MicroPython parses source on the board: keep it small and ASCII
    for name in ("main.py", "galvo_hw.py"):
        text = (FIRMWARE_DIR / name).read_bytes()
        assert text.isascii() and len(text) < 16_000, name


def test_micropython_compiles_the_firmware(tmp_path) -> None:
    """MicroPython's own compiler (mpy-cross) accepts both files: no CPython-only syntax."""
    import shutil
    import subprocess

    pytest.importorskip("mpy_cross", reason="pip install mpy-cross to check the firmware")
    exe = shutil.which("mpy-cross", path=str(Path(sys.executable).parent))
    if exe is None:
        pytest.skip("mpy-cross is not on the venv's PATH")
    for name in ("main.py", "galvo_hw.py"):
        out = tmp_path / name.replace(".py", ".mpy")
        p = subprocess.run(
            [exe, "-o", str(out), str(FIRMWARE_DIR / name)],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert p.returncode == 0, p.stderr
        assert out.stat().st_size > 0
