"""Shared by ``fluxprobe acquire`` and ``fluxprobe scan``: opening the lab from the options.

The config format, the device wiring and the runs are :mod:`fluxprobe.lab`'s (the same as
the daemon's); this module only maps ``--config``, ``--scene`` and ``--fast`` onto them.
Heavy imports happen inside the functions.
"""

from __future__ import annotations

import argparse
import math
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from fluxprobe.lab import Lab


def quiet_library_logs() -> None:
    """Keep driver warnings (retries, overruns) off the terminal: the command reports
    faults itself in one line.  Logging stays untouched when the application configured
    it (root handlers exist) or ``FLUXPROBE_DEBUG=1``."""
    import logging
    import os

    root = logging.getLogger()
    if not root.handlers and os.environ.get("FLUXPROBE_DEBUG") != "1":
        root.addHandler(logging.NullHandler())


def parse_pair(text: str, what: str) -> tuple[float, float]:
    """``"A,B"`` → two finite floats (argparse-friendly errors via InputError)."""
    from fluxprobe.errors import InputError

    parts = text.split(",")
    try:
        a, b = (float(v) for v in parts)
    except ValueError:
        raise InputError(f"{what} must be two numbers 'A,B', got {text!r}") from None
    if not (math.isfinite(a) and math.isfinite(b)):
        raise InputError(f"{what} must be finite, got {text!r}")
    return a, b


def open_lab(args: argparse.Namespace, *, need_galvo: bool) -> Lab:
    """The :class:`fluxprobe.lab.Lab` of ``--config FILE``, ``--scene`` and ``--fast``."""
    from fluxprobe.lab import Lab, load_lab_config

    config = load_lab_config(args.config).with_overrides(
        scene=args.scene, paced=False if args.fast else None
    )
    return Lab(config, need_galvo=need_galvo)
