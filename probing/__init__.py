"""Pure flux-probing computation: arrays in, arrays out. Imports nothing of ours.

The public surface (imported lazily, so ``import probing`` stays light)::

    from probing import Stream, probe, probe_oracle, fluxrec, adaptive_fluxrec
    from probing import parse_band, FluxFunction, load_scene, simulate, compensate
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "Stream": "probing.stream",
    "probe": "probing.probe",
    "probe_oracle": "probing.probe",
    "fluxrec": "probing.scan",
    "oracle_result": "probing.scan",
    "ScanResult": "probing.scan",
    "adaptive_fluxrec": "probing.adaptive",
    "parse_band": "probing.plan",
    "FluxFunction": "probing.flux",
    "NufftSettings": "probing.nufft",
    "load_scene": "probing.simulate",
    "scene_from_dict": "probing.simulate",
    "simulate": "probing.simulate",
    "compensate": "probing.deadtime",
    "FluxprobeError": "probing.errors",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    mod = _EXPORTS.get(name)
    if mod is None:
        raise AttributeError(f"module 'probing' has no attribute {name!r}")
    return getattr(importlib.import_module(mod), name)


def __dir__():
    return __all__
