"""Draw the galvo controller's wiring (docs/hardware/wiring.svg and .png) with schemdraw.

    pip install schemdraw            # drawing only; fluxprobe does not need it
    python docs/hardware/wiring.py   # rewrites wiring.svg and wiring.png beside this file

The part values are those of ``drivers/firmware/galvo_hw.py`` (pins, VREF, gain) and of
docs/hardware.md (resistors); the Y axis is the X axis' copy on DAC channel B.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import schemdraw  # noqa: E402
import schemdraw.elements as elm  # noqa: E402

HERE = Path(__file__).resolve().parent


def pin(name: str, side: str, anchor: str) -> elm.IcPin:
    return elm.IcPin(name=name, side=side, anchorname=anchor)


def end(d, at, text: str, loc: str = "right") -> None:
    """An open terminal at ``at`` with ``text`` beside it."""
    d.add(elm.Dot(open=True).at(at).label(text, loc=loc, fontsize=9))


def draw(out_svg: Path, out_png: Path) -> None:
    schemdraw.config(fontsize=10, lw=1.1)
    with schemdraw.Drawing(show=False) as d:
        # --- the Pico (pins listed bottom to top on each side) ---------------------------
        p = d.add(
            elm.Ic(
                pins=[
                    pin("GP15 LINE", "left", "LINE"),
                    pin("GP14 PIXEL", "left", "PIX"),
                    pin("GND", "left", "GND"),
                    pin("GP1 UART0 RX", "left", "RX"),
                    pin("GP0 UART0 TX", "left", "TX"),
                    pin("GP19 SPI0 TX", "right", "MOSI"),
                    pin("GP18 SPI0 SCK", "right", "SCK"),
                    pin("GP17 SYNC", "right", "SYNC"),
                ],
                size=(6.4, 6.0),
                pinspacing=1.0,
                leadlen=0.8,
            )
            .at((0, 0))
            .right()
        )
        d.add(
            elm.Label()
            .at((p.SCK[0] - 4.0, p.LINE[1] - 1.5))
            .label("Raspberry Pi Pico\nRP2040, MicroPython\nmain.py + galvo_hw.py")
        )
        for a, text in (
            ("TX", "to USB-serial RX (3.3 V TTL)"),
            ("RX", "from USB-serial TX"),
            ("PIX", "74HCT125 → 50 Ω coax → PicoHarp marker M2 (pixel start)"),
            ("LINE", "74HCT125 → 50 Ω coax → PicoHarp marker M4 (line start)"),
        ):
            at = getattr(p, a)
            d.add(elm.Line().at(at).left(0.8))
            end(d, (at[0] - 0.8, at[1]), text, loc="left")
        d.add(elm.Gap().at(p.LINE).left(9.5))  # room for the labels in the bounding box
        d.add(elm.Line().at(p.GND).left(0.8))
        d.add(elm.Ground())

        # --- the DAC -----------------------------------------------------------------------
        dac = d.add(
            elm.Ic(
                pins=[
                    pin("DIN (6)", "left", "DIN"),
                    pin("SCLK (7)", "left", "SCLK"),
                    pin("SYNC (8)", "left", "SYNC"),
                    pin("VOUTB (5)", "right", "VB"),
                    pin("VOUTA (4)", "right", "VA"),
                    pin("VREF (2)", "top", "VREF"),
                ],
                size=(5.0, 4.0),
                pinspacing=1.0,
                leadlen=0.8,
            )
            .right()
            .anchor("SYNC")
            .at((p.SYNC[0] + 3.0, p.SYNC[1]))
        )
        d.add(
            elm.Label()
            .at((dac.VREF[0], dac.DIN[1] - 1.3))
            .label("DAC8552, AVDD 3.3 V, outputs 0..VREF")
        )
        for a, b in (("SYNC", "SYNC"), ("SCK", "SCLK"), ("MOSI", "DIN")):
            d.add(elm.Line().at(getattr(p, a)).to(getattr(dac, b)))
        d.add(elm.Label().at((p.SYNC[0] + 1.5, p.SYNC[1] + 0.35)).label("SPI mode 1"))

        # --- VREF and its buffered half (U2A) -------------------------------------------
        y_ref = dac.VREF[1] + 5.5
        d.add(elm.Line().at(dac.VREF).toy(y_ref))
        vref = d.add(elm.Dot().at((dac.VREF[0], y_ref)))
        d.add(elm.Line().at((dac.VREF[0] - 1.5, y_ref)).to(vref.center))
        end(d, (dac.VREF[0] - 1.5, y_ref), "REF5025: VREF = 2.500 V", loc="left")
        d.add(elm.Line().at(vref.center).right(2.0))
        ra = d.add(elm.Resistor().down(2.0).label("10.0k", loc="bottom"))
        mid = d.add(elm.Dot().at(ra.end))
        d.add(elm.Resistor().at(mid.center).down(2.0).label("10.0k", loc="bottom"))
        d.add(elm.Ground())
        u2 = d.add(
            elm.Opamp(leads=True).right().anchor("in2").at((mid.center[0] + 1.5, mid.center[1]))
        )
        d.add(elm.Line().at(mid.center).to(u2.in2))
        fb = d.add(elm.Line().at(u2.out).up(1.4))
        d.add(elm.Line().at(fb.end).tox(u2.in1[0] - 0.4))
        d.add(elm.Line().toy(u2.in1[1]))
        d.add(elm.Line().to(u2.in1))
        d.add(elm.Label().at((u2.out[0] - 1.3, u2.out[1] - 1.3)).label("U2A buffer"))

        # --- X axis: difference amplifier U3A -----------------------------------------------
        r1p = d.add(elm.Resistor().at(dac.VA).right(3.0).label("R1 2.00k"))
        nplus = d.add(elm.Dot().at(r1p.end))
        d.add(elm.Resistor().at(nplus.center).down(2.2).label("R2 16.0k", loc="bottom"))
        d.add(elm.Ground())
        x_amp = max(nplus.center[0] + 3.0, u2.out[0] + 5.0)
        u3 = d.add(elm.Opamp(leads=True).right().anchor("in2").at((x_amp, dac.VA[1])))
        d.add(elm.Line().at(nplus.center).to(u3.in2))
        y_top = u3.in1[1] + 1.6
        half = d.add(elm.Line().at(u2.out).toy(y_top))
        d.add(elm.Dot())
        d.add(
            elm.Label().at((half.end[0] - 0.2, y_top - 0.45)).label("VREF/2 = 1.250 V", loc="left")
        )
        xm = u3.in1[0] - 0.4
        d.add(elm.Resistor().at(half.end).to((xm, y_top)).label("R1 2.00k"))
        nminus = d.add(elm.Dot().at((xm, y_top)))
        d.add(elm.Line().at(nminus.center).toy(u3.in1[1]))
        d.add(elm.Line().to(u3.in1))
        rf = d.add(elm.Resistor().at(nminus.center).to((u3.out[0] + 0.6, y_top)).label("R2 16.0k"))
        d.add(elm.Line().at(rf.end).toy(u3.out[1]))
        d.add(elm.Line().to(u3.out))
        d.add(
            elm.Label()
            .at((u3.out[0] - 1.2, u3.out[1] - 1.9))
            .label("U3A OPA2277 on ±15 V\nV_out = 8·(V_A − 1.25 V)")
        )
        ro = d.add(elm.Resistor().at((u3.out[0] + 0.6, u3.out[1])).right(2.2).label("100 Ω"))
        end(d, ro.end, "GVS012 X command input\n±10 V ↔ ±12.5° at 0.8 V/°")
        d.add(elm.Gap().at(ro.end).right(5.5))  # room for the label in the bounding box

        # --- Y axis --------------------------------------------------------------------------
        yb = d.add(elm.Line().at(dac.VB).right(0.6))
        d.add(elm.Line().at(yb.end).down(3.4))
        end(
            d,
            (yb.end[0], yb.end[1] - 3.4),
            "VOUTB → U3B, the same R1/R2 stage → GVS012 Y command input",
        )
        d.save(str(out_svg))
        d.save(str(out_png), dpi=110)


if __name__ == "__main__":
    draw(HERE / "wiring.svg", HERE / "wiring.png")
    print(f"wrote {HERE / 'wiring.svg'} and {HERE / 'wiring.png'}")
