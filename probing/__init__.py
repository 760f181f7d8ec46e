"""Pure flux-probing computation: arrays in, arrays out. Imports nothing of ours.

The public surface (imported lazily, so ``import probing`` stays light)::

    from fluxprobe.probing import Stream, probe, probe_oracle, fluxrec, adaptive_fluxrec
    from fluxprobe.probing import parse_band, FluxFunction, load_scene, simulate, compensate
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "Stream": "fluxprobe.probing.stream",
    "probe": "fluxprobe.probing.direct",
    "probe_oracle": "fluxprobe.probing.direct",
    "fluxrec": "fluxprobe.probing.scan",
    "oracle_result": "fluxprobe.probing.scan",
    "ScanResult": "fluxprobe.probing.scan",
    "adaptive_fluxrec": "fluxprobe.probing.adaptive",
    "AdaptivePlan": "fluxprobe.probing.adaptive",
    "parse_band": "fluxprobe.probing.plan",
    "FluxFunction": "fluxprobe.probing.flux",
    "NufftSettings": "fluxprobe.probing.nufft",
    "load_scene": "fluxprobe.probing.simulate",
    "scene_from_dict": "fluxprobe.probing.simulate",
    "simulate": "fluxprobe.probing.simulate",
    "compensate": "fluxprobe.probing.deadtime",
    "FluxprobeError": "fluxprobe.errors",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    mod = _EXPORTS.get(name)
    if mod is None:
        raise AttributeError(f"module 'probing' has no attribute {name!r}")
    return getattr(importlib.import_module(mod), name)


def __dir__() -> list[str]:
    return __all__
