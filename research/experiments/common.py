"""What every experiment returns, and the registry of experiments by name."""

from __future__ import annotations

import importlib
from dataclasses import asdict, dataclass, field, is_dataclass
from types import ModuleType
from typing import Any

import numpy as np

from fluxprobe.errors import InputError

__all__ = ["EXPERIMENTS", "ExperimentResult", "get_experiment", "jsonable"]

EXPERIMENTS = {
    "pulse-train": "fluxprobe.research.experiments.pulse_train",
    "dead-time": "fluxprobe.research.experiments.dead_time",
    "normality": "fluxprobe.research.experiments.normality",
    "nlos": "fluxprobe.research.experiments.nlos",
    "e23": "fluxprobe.research.experiments.e23",
}


@dataclass
class ExperimentResult:
    """The outcome of one experiment run.

    Attributes
    ----------
    name : str
        Experiment name (a key of :data:`EXPERIMENTS`).
    mode : str
        ``"quick"``, ``"medium"``, ``"full"`` or ``"custom"``.
    config : dict
        The configuration that ran (JSON-able).
    table : list of dict
        One row per measured point (JSON-able scalars).
    summary : dict
        Aggregates the tests assert on and ``docs/experiments.md`` quotes.
    arrays : dict of str → ndarray
        Data for the plots (not written to JSON).
    runtime_s : float
        Wall-clock seconds.
    """

    name: str
    mode: str
    config: dict[str, Any]
    table: list[dict[str, Any]]
    summary: dict[str, Any]
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    runtime_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return jsonable(
            {
                "name": self.name,
                "mode": self.mode,
                "config": self.config,
                "summary": self.summary,
                "table": self.table,
                "runtime_seconds": self.runtime_s,
            }
        )


def jsonable(x: Any) -> Any:
    """Plain JSON types: numpy scalars → Python, non-finite floats → None, tuples → lists
    (anything else, e.g. a str or an int, as it is)."""
    if is_dataclass(x) and not isinstance(x, type):
        return jsonable(asdict(x))
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return [jsonable(v) for v in x.tolist()]
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        v = float(x)
        return v if np.isfinite(v) else None
    if isinstance(x, (np.bool_,)):
        return bool(x)
    return x


def get_experiment(name: str) -> ModuleType:
    """The module of an experiment by name (``pulse-train``, ``dead-time``, …)."""
    try:
        mod = EXPERIMENTS[name]
    except KeyError:
        raise InputError(
            f"unknown experiment {name!r}; choose one of {', '.join(EXPERIMENTS)}"
        ) from None
    return importlib.import_module(mod)
