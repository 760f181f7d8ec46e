"""Overlays on rendered frames: the time stamp (top left) and the scale bar (bottom left).

The rule (one place, used by every viewable render: ``fluxprobe render``, the daemon's
render job, GIF / PNG / MP4 frames and the frames of a ``.png`` sheet): an overlay is drawn
only on a frame at least :data:`OVERLAY_MIN_PX` (96) display pixels wide **and** high
(the size after ``--scale``), and only when its whole box, :data:`MARGIN_PX` from the
frame's edges, fits the frame's width.  Each then covers one corner strip of at most
~15 display pixels of the ≥ 96 (the default font's text is 11 px high): the image stays
visible.  A smaller frame (a 3×3 or 8×8 scan at the default ``--scale 8``: 24 or 64 px)
is written bare, every pixel the image's; a larger ``--scale`` (e.g. 32 for a 3×3 scan)
brings the overlays back.  A ``.png`` sheet's row titles sit in a band above each row,
outside the frames, and are always drawn.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from PIL import Image

__all__ = ["OVERLAY_MIN_PX", "MARGIN_PX", "overlays_allowed", "fits", "draw_stamp"]

#: smallest frame width and height (display pixels) that carries overlays
OVERLAY_MIN_PX = 96
#: distance of an overlay from the frame's edges (display pixels)
MARGIN_PX = 3


def overlays_allowed(size: tuple[int, int]) -> bool:
    """True when a frame of ``size = (width, height)`` display pixels may carry overlays."""
    w, h = size
    return w >= OVERLAY_MIN_PX and h >= OVERLAY_MIN_PX


def fits(size: tuple[int, int], width_px: float) -> bool:
    """True when an overlay ``width_px`` wide, ``MARGIN_PX`` from both side edges, may be
    drawn on a frame of ``size`` (see the module docstring)."""
    return overlays_allowed(size) and width_px + 2 * MARGIN_PX <= size[0]


def draw_stamp(image: Image.Image, text: str) -> bool:
    """Draw ``text`` (the frame's time stamp) in white at the top left of a PIL image, in
    place, when the rule allows it.

    Returns
    -------
    bool
        Whether it was drawn.
    """
    from PIL import ImageDraw

    draw = ImageDraw.Draw(image)
    x0, _, x1, _ = draw.textbbox((MARGIN_PX, 2), text)
    if not fits(image.size, x1 - x0):
        return False
    draw.text((MARGIN_PX, 2), text, fill=(255, 255, 255))
    return True
