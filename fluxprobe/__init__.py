"""fluxprobe: passive ultra-wideband single-photon flux probing.

The root package holds what every layer shares: the version, the exception tree
(:mod:`fluxprobe.errors`), the HTTP wire contract (:mod:`fluxprobe.contract`), and the
curated public API below.  The layers are subpackages (``fluxprobe.probing``,
``fluxprobe.storage``, ``fluxprobe.drivers``, ``fluxprobe.lab``, ``fluxprobe.server``,
``fluxprobe.client``, ``fluxprobe.cli``); ``docs/architecture.md`` draws their arrows.

Notebook use::

    from fluxprobe import open_input, fluxrec, parse_band, FluxFunction

    stream = open_input("measurement.ptu", channel=1)        # Stream: ticks + resolution
    result = fluxrec(stream, [parse_band("0:1e6")])          # ScanResult
    phi = result.flux_function()                             # FluxFunction
    phi.evaluate([0.0, 1e-3])                                # photons/s at t (s from tick 0)

The names are imported lazily, so ``import fluxprobe`` stays light (no numerics, no zarr).
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable
from typing import Any

__version__ = "0.2.0"

_EXPORTS = {
    # streams and inputs
    "Stream": "fluxprobe.probing.stream",
    "open_input": "fluxprobe.storage.inputs",
    # probing
    "probe": "fluxprobe.probing.direct",
    "probe_oracle": "fluxprobe.probing.direct",
    "fluxrec": "fluxprobe.probing.scan",
    "oracle_result": "fluxprobe.probing.scan",
    "ScanResult": "fluxprobe.probing.scan",
    "adaptive_fluxrec": "fluxprobe.probing.adaptive",
    "AdaptivePlan": "fluxprobe.probing.adaptive",
    "parse_band": "fluxprobe.probing.plan",
    "NufftSettings": "fluxprobe.probing.nufft",
    "compensate": "fluxprobe.probing.deadtime",
    "FluxFunction": "fluxprobe.probing.flux",
    # the simulated lab
    "load_scene": "fluxprobe.probing.simulate",
    "scene_from_dict": "fluxprobe.probing.simulate",
    "simulate": "fluxprobe.probing.simulate",
    # errors
    "FluxprobeError": "fluxprobe.errors",
    "InputError": "fluxprobe.errors",
}

__all__ = sorted([*_EXPORTS, "__version__"])


def lazy_getattr(package: str, exports: dict[str, str]) -> Callable[[str], Any]:
    """A package's module ``__getattr__`` (PEP 562) that imports each of ``exports`` (name →
    module) on first use and keeps it in the package's namespace; used here and by
    :mod:`fluxprobe.server`."""

    def __getattr__(name: str) -> Any:
        mod = exports.get(name)
        if mod is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(mod), name)
        setattr(sys.modules[package], name, value)
        return value

    return __getattr__


__getattr__ = lazy_getattr(__name__, _EXPORTS)


def __dir__() -> list[str]:
    return __all__
