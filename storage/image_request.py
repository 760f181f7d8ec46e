"""The request of an image (``fluxprobe image`` and the daemon's image jobs), checked once.

:meth:`ImageRequest.build` validates the options the way the caller spells them
(``names="cli"``: ``--frequencies``; ``"api"``: ``frequencies_hz``), as
:meth:`fluxprobe.probing.pipeline.ProbeRequest.build` does for probing;
:meth:`ImageRequest.kwargs` are the keyword arguments of
:func:`fluxprobe.storage.imaging.image_scan`.  The command line and the daemon both build
their request here, so they refuse and run the same things.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

from fluxprobe.errors import InputError
from fluxprobe.probing.opencl import require_available as require_opencl
from fluxprobe.probing.plan import BandSpec, parse_band

__all__ = ["ImageRequest", "IMAGE_ENGINES"]

#: the engines an image is probed with (``auto`` is the lattice engine)
IMAGE_ENGINES = {"auto": "lattice", "lattice": "lattice", "direct": "direct", "opencl": "opencl"}

_NAMES = {
    "cli": {
        "frequencies": "--frequencies",
        "fundamentals": "--fundamentals",
        "harmonic_max_hz": "--harmonic-max",
        "fmax_hz": "--fmax",
        "bands": "--band",
        "discovery_pixels": "--discovery-pixels",
        "cross_orders": "--cross-orders",
        "refine_pixels": "--refine-pixels",
        "workers": "--workers",
        "engine": "--engine",
    },
    "api": {
        "frequencies": "frequencies_hz",
        "fundamentals": "fundamentals_hz",
        "harmonic_max_hz": "harmonic_max_hz",
        "fmax_hz": "fmax_hz",
        "bands": "bands",
        "discovery_pixels": "discovery_pixels",
        "cross_orders": "cross_orders",
        "refine_pixels": "refine_pixels",
        "workers": "workers",
        "engine": "engine",
    },
}


@dataclass(frozen=True)
class ImageRequest:
    """What :func:`~fluxprobe.storage.imaging.image_scan` does with a scan (its options)."""

    frequencies: tuple[float, ...] | None = None
    fundamentals: tuple[float, ...] | None = None
    discovery_pixels: int | tuple[int, ...] = 1
    discovery: str = "pooled"
    refine_pixels: int = 16
    fmax_hz: float | None = None
    bands: tuple[BandSpec, ...] | None = None
    band_texts: tuple[str, ...] | None = None
    harmonic_max_hz: tuple[float, ...] | None = None
    cross_orders: int = 2
    dead_time_s: float | None = None
    alignment: str = "auto"
    sync_hz: float | None = None
    marker_mask: int = 1
    engine: str = "lattice"
    workers: int = 1

    @classmethod
    def build(cls, *, names: str = "api", **fields: Any) -> ImageRequest:
        """A validated request from keyword fields (``None`` is unset).

        Raises
        ------
        InputError, PlanError
            One line naming the problem in the caller's vocabulary (``names``).
        """
        n = _NAMES[names]
        kw = {k: v for k, v in fields.items() if v is not None}
        given = [kw.get("frequencies") is not None, kw.get("fundamentals") is not None]
        if sum(given) > 1:
            raise InputError(f"give only one of {n['frequencies']} and {n['fundamentals']}")
        if not any(given) and kw.get("fmax_hz") is None and not kw.get("bands"):
            what = f"{n['frequencies']}, {n['fundamentals']}, {n['fmax_hz']} or {n['bands']}"
            raise InputError(f"give {what}" if names == "cli" else f"an image job needs {what}")
        for name in ("frequencies", "fundamentals", "harmonic_max_hz"):
            if name in kw:
                v = tuple(float(f) for f in kw[name])
                if not all(math.isfinite(f) and f >= 0 for f in v):
                    raise InputError(f"{n[name]} must be finite and non-negative")
                kw[name] = v
        dp = kw.get("discovery_pixels", 1)
        if isinstance(dp, int) and dp < 1:
            raise InputError(f"{n['discovery_pixels']} must be ≥ 1")
        kw["discovery_pixels"] = dp if isinstance(dp, int) else tuple(int(i) for i in dp)
        for name in ("cross_orders", "refine_pixels"):
            if int(kw.get(name, 0)) < 0:
                raise InputError(f"{n[name]} must be ≥ 0")
        if int(kw.get("workers", 1)) < 1:
            raise InputError(f"{n['workers']} must be ≥ 1")
        engine = IMAGE_ENGINES.get(kw.get("engine", "auto"))
        if engine is None:
            raise InputError(
                f"{n['engine']} {kw.get('engine')!r} cannot image: lattice, direct, opencl"
            )
        if engine == "opencl":
            require_opencl(f"{n['engine']} opencl")
        kw["engine"] = engine
        if kw.get("bands"):
            kw["band_texts"] = tuple(str(b) for b in kw["bands"])
            kw["bands"] = tuple(parse_band(b) for b in kw["band_texts"])
        else:
            kw.pop("bands", None)
        return cls(**kw)

    def kwargs(self) -> dict[str, Any]:
        """The keyword arguments of :func:`~fluxprobe.storage.imaging.image_scan`."""
        out = {k: v for k, v in asdict(self).items() if k != "band_texts"}
        out["bands"] = list(self.bands) if self.bands else None  # asdict copied them
        for k in ("frequencies", "fundamentals", "harmonic_max_hz"):
            out[k] = None if out[k] is None else list(out[k])
        dp = self.discovery_pixels
        out["discovery_pixels"] = dp if isinstance(dp, int) else list(dp)
        return out
