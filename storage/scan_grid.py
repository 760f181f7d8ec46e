"""Where a raster scan's pixels lie: their order and nominal galvo positions.

Its own module so that the scan writer (:mod:`storage.scan`) and reader
(:mod:`storage.scan_reader`) share it without importing each other.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from fluxprobe.errors import InputError

from .layout import PATTERNS

__all__ = ["grid_positions", "scan_order"]


def scan_order(nx: int, ny: int, pattern: str = "raster") -> tuple[np.ndarray, np.ndarray]:
    """Column and row of every pixel in scan order.

    Returns
    -------
    ix, iy : int64[nx·ny]
        Pixel ``i`` lies in column ``ix[i]``, row ``iy[i]``.  ``"raster"`` runs every row
        left to right; ``"serpentine"`` runs odd rows right to left.
    """
    if pattern not in PATTERNS:
        raise InputError(f"scan pattern must be one of {PATTERNS}, got {pattern!r}")
    i = np.arange(nx * ny, dtype=np.int64)
    iy, ix = np.divmod(i, nx)
    if pattern == "serpentine":
        odd = (iy % 2) == 1
        ix[odd] = nx - 1 - ix[odd]
    return ix, iy


def grid_positions(
    nx: int,
    ny: int,
    pattern: str,
    x_range: Sequence[float] | None,
    y_range: Sequence[float] | None,
) -> np.ndarray:
    """Nominal scanner (x, y) of every pixel in scan order: float64[nx·ny, 2].

    Column ``ix`` of ``nx`` lies at ``linspace(x_range[0], x_range[1], nx)[ix]`` (rows
    likewise); a coordinate whose range is None is NaN.
    """
    pos = np.full((nx * ny, 2), np.nan)
    ix, iy = scan_order(nx, ny, pattern)
    if x_range is not None:
        pos[:, 0] = np.linspace(x_range[0], x_range[1], nx)[ix]
    if y_range is not None:
        pos[:, 1] = np.linspace(y_range[0], y_range[1], ny)[iy]
    return pos
