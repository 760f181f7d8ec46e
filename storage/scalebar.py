"""The scale bar of a rendered video: what one image pixel spans, and a bar of a round length.

A scan store records its grid in galvo coordinates (``x_range``, ``y_range``: the first and
last column/row, mechanical degrees, ``position_units``).  A galvo turns the beam by twice
its mechanical angle, so the one physical unit every scan can honestly state is the optical
angle: the pitch is ``2·|x_last − x_first|/(nx − 1)`` degrees, shown in mrad.  A length at
the scene needs a distance, which only a simulated scene knows: the built-in lab scenes name
a reference plane (the fan: its blades at 0.8 m; the panels behind are 1.0–1.2 m away,
where a pixel is 25–50 % larger), and the pitch there is the mean over the field,
``1000·z·|tan 2x_last − tan 2x_first|/(nx − 1)`` mm (the simulated pixel ray is
``(tan 2x, tan 2y, 1)``, :mod:`probing.simulate.lab`).  :func:`scan_geometry` makes that
choice from the scan's attributes and the image store records it (``geometry``);
:func:`choose_bar` picks the bar, :func:`draw_bar` draws it, bottom left, only on frames
large enough for overlays (:mod:`storage.overlay`: at least 96 display pixels wide and high,
the bar and its label within the width); a tiny render is written without it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from PIL.Image import Image

__all__ = ["scan_geometry", "choose_bar", "draw_bar", "BAR_HEIGHT_PX"]

from .overlay import MARGIN_PX as _MARGIN
from .overlay import fits

#: thickness of the drawn bar (display pixels)
BAR_HEIGHT_PX = 2

#: a bar: (length, units, label, display_px), :func:`choose_bar`
Bar = tuple[float, str, str, int]


def _pitch(rng: Sequence[float] | None, n: int, z_m: float | None) -> float | None:
    """Pitch of one pixel along an axis: optical mrad, or mm at distance ``z_m``."""
    if rng is None or n < 2:
        return None
    a, b = (float(v) for v in rng)
    if z_m is None:
        return 2.0 * abs(b - a) / (n - 1) * math.pi / 180.0 * 1e3
    ta, tb = math.tan(math.radians(2 * a)), math.tan(math.radians(2 * b))
    return 1e3 * z_m * abs(tb - ta) / (n - 1)


def scan_geometry(attrs: Mapping[str, Any]) -> dict[str, Any] | None:
    """What one pixel of a scan spans (``None`` when the store records no grid).

    Parameters
    ----------
    attrs : dict
        A scan store's attributes (``nx``, ``ny``, ``x_range``, ``y_range``,
        ``position_units``, ``scene``).

    Returns
    -------
    dict or None
        ``units`` ("mm" or "mrad"), ``pitch_x`` and ``pitch_y`` (units per pixel; None
        along an axis of one pixel), ``basis`` (how they were derived), ``distance_m``
        (the reference plane, mm only), ``x_range``/``y_range`` (the grid, deg).
    """
    from fluxprobe.probing.simulate.lab import LAB_SCENES  # deferred: heavy (pulls scipy)

    nx, ny = int(attrs.get("nx", 0)), int(attrs.get("ny", 0))
    xr, yr = attrs.get("x_range"), attrs.get("y_range")
    if xr is None and yr is None:
        return None
    if str(attrs.get("position_units", "deg")) != "deg":
        return None
    scene = attrs.get("scene") or {}
    lab = LAB_SCENES.get(str(scene.get("lab"))) if isinstance(scene, dict) else None
    z = getattr(lab, "scale_plane_m", None)
    out: dict[str, Any] = {"x_range": xr, "y_range": yr, "nx": nx, "ny": ny}
    if lab is not None and z is not None:
        out |= {
            "units": "mm",
            "distance_m": float(z),
            "basis": f"mean pitch on the {lab.scale_plane} at {float(z):g} m of the simulated "
            f"'{scene.get('lab')}' scene (pixel ray (tan 2x, tan 2y, 1), galvo x, y in "
            "mechanical degrees)",
        }
    else:
        out |= {
            "units": "mrad",
            "distance_m": None,
            "basis": "optical angle: twice the galvo's mechanical angle (no scene distance "
            "is known)",
        }
    out["pitch_x"] = _pitch(xr, nx, z)
    out["pitch_y"] = _pitch(yr, ny, z)
    if out["pitch_x"] is None and out["pitch_y"] is None:
        return None
    return out


def choose_bar(
    geometry: Mapping[str, Any] | None, nx: int, scale: int, *, fraction: float = 0.3
) -> Bar | None:
    """A bar of a round length (1, 2 or 5 × 10^k) at most ``fraction`` of the width.

    Returns
    -------
    (length, units, label, display_px) or None
        ``display_px = round(length / pitch_x · scale)``; None without a horizontal pitch
        or when even the shortest sensible bar would be under 4 display pixels.
    """
    if not geometry or not geometry.get("pitch_x"):
        return None
    pitch = float(geometry["pitch_x"])
    span = fraction * nx * pitch
    if not span > 0:
        return None
    k = math.floor(math.log10(span))
    length = max(m * 10.0**k for m in (1, 2, 5) if m * 10.0**k <= span * (1 + 1e-12))
    px = round(length / pitch * scale)
    if px < 4:
        return None
    units = geometry["units"]
    return length, units, f"{length:g} {units}", px


def draw_bar(image: Image, bar: Bar | None) -> bool:
    """Draw ``bar`` (from :func:`choose_bar`) at the bottom left of a PIL image, in place:
    a white bar ``BAR_HEIGHT_PX`` high starting ``MARGIN_PX`` (3) pixels from the left and
    bottom edges, its label just above it; only when the frame may carry overlays and bar
    and label fit its width (:func:`storage.overlay.fits`).

    Returns
    -------
    bool
        Whether it was drawn.
    """
    from PIL import ImageDraw  # deferred: heavy (Pillow), images only

    if bar is None:
        return False
    _, _, label, px = bar
    w, h = image.size
    y1 = h - _MARGIN
    y0 = y1 - BAR_HEIGHT_PX
    draw = ImageDraw.Draw(image)
    x0, _, x1, _ = draw.textbbox((_MARGIN, y0 - 12), label)
    if not fits(image.size, max(px, x1 - x0)):
        return False
    draw.rectangle((_MARGIN, y0, _MARGIN + px - 1, y1 - 1), fill=(255, 255, 255))
    draw.text((_MARGIN, y0 - 12), label, fill=(255, 255, 255))
    return True
