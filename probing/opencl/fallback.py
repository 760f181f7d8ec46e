"""The numpy engine: same interface as :class:`~probing.opencl.engine.OpenCLEngine`.

Used when no OpenCL device exists, so that callers never depend on OpenCL.  It delegates to
the exact reference :func:`probing.probe.probe_words` (float64 cos/sin of exact phase words)
and therefore gives the answers the OpenCL ``"float64"`` precision is tested against.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np
import numpy.typing as npt

from fluxprobe.errors import InputError

from ..direct import probe_words as _reference
from ..phase import grid_words
from .adapter import available
from .engine import PRECISIONS, OpenCLEngine, Word128, _ticks_u64, _window, _word128, _words
from .errors import OpenCLUnavailable

__all__ = ["NumpyEngine", "default_engine", "require_available"]

_log = logging.getLogger(__name__)


class NumpyEngine:
    """Reference engine on the CPU; ``precision`` is accepted and always computed as float64."""

    precision = "float64"

    def __init__(self, reason: str = "requested") -> None:
        self.reason = reason

    def describe(self) -> dict[str, Any]:
        return {"engine": "numpy", "device": "numpy (CPU)", "platform": "numpy",
                "precision": "float64", "reason": self.reason}  # fmt: skip

    @staticmethod
    def _check(precision: str | None) -> None:
        if precision is not None and precision not in PRECISIONS:
            raise InputError(f"precision must be one of {PRECISIONS}, got {precision!r}")

    def probe_words(
        self,
        ticks: npt.ArrayLike,
        hi: npt.ArrayLike,
        lo: npt.ArrayLike,
        window_s: float,
        *,
        precision: str | None = None,
    ) -> np.ndarray:
        self._check(precision)
        h, l_ = _words(hi, lo)
        return _reference(_ticks_u64(ticks).view(np.int64), h, l_, _window(window_s))

    def probe_grid(
        self,
        ticks: npt.ArrayLike,
        start_word: Word128,
        step_word: Word128,
        count: int,
        window_s: float,
        *,
        precision: str | None = None,
    ) -> np.ndarray:
        self._check(precision)
        count = int(count)
        if count < 0:
            raise InputError(f"count must be ≥ 0, got {count}")
        h, l_ = grid_words(_word128(start_word, "start_word"), _word128(step_word, "step_word"),
                           count)  # fmt: skip
        return self.probe_words(ticks, h, l_, window_s)

    def probe_pixels(
        self,
        ticks: npt.ArrayLike,
        offsets: npt.ArrayLike,
        window_s: npt.ArrayLike,
        hi: npt.ArrayLike,
        lo: npt.ArrayLike,
        *,
        precision: str | None = None,
    ) -> np.ndarray:
        self._check(precision)
        n = _ticks_u64(ticks).view(np.int64)
        off = np.asarray(offsets, dtype=np.int64)
        if (
            off.ndim != 1
            or off.size < 1
            or off[0] < 0
            or off[-1] > n.size
            or np.any(np.diff(off) < 0)
        ):
            raise InputError(f"offsets must be non-decreasing int64[P+1] within [0, {n.size}]")
        h, l_ = _words(hi, lo)
        wins = np.broadcast_to(np.asarray(window_s, dtype=np.float64), (off.size - 1,))
        out = np.zeros((off.size - 1, h.size), dtype=np.complex128)
        for p in range(off.size - 1):
            out[p] = _reference(n[off[p] : off[p + 1]], h, l_, _window(wins[p], "window_s"))
        return out


def default_engine(
    device: str | None = None, *, precision: str = "float64"
) -> OpenCLEngine | NumpyEngine:
    """An :class:`OpenCLEngine` on the configured device, else a :class:`NumpyEngine`.

    Never raises for a missing device: the reason is logged and kept in ``describe()``.
    """
    try:
        return OpenCLEngine(device, precision=precision)
    except OpenCLUnavailable as exc:
        _log.info("OpenCL unavailable, using numpy: %s", exc)
        return NumpyEngine(reason=str(exc))


def require_available(what: str = "engine opencl", device: str | None = None) -> None:
    """Refuse an explicit request for OpenCL in one line when no device builds kernels.

    Raises
    ------
    InputError
        ``"{what}: {reason}"``, the reason naming the runtime (see :func:`available`).
    """
    ok = available(device)
    if not ok:
        raise InputError(f"{what}: {ok.reason}")
