"""Helpers shared by CLI subcommands: numbers, inputs, progress, JSON output."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Callable
from fractions import Fraction
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np

    from fluxprobe.probing.stream import Stream

from fluxprobe.errors import InputError, StreamError


class HelpText:
    """A help fragment computed only when the help is shown, so that building the parser
    imports nothing heavy: ``help_fields(action, NAME=HelpText(fn))`` fills ``%(NAME)s`` of
    the action's help."""

    def __init__(self, fn: Callable[[], object]) -> None:
        self._fn = fn

    def __str__(self) -> str:
        return str(self._fn())


def help_fields(action: argparse.Action, **fields: object) -> None:
    """Give ``action`` the attributes its help names as ``%(NAME)s`` (argparse formats the
    help with the action's attributes)."""
    for name, value in fields.items():
        setattr(action, name, value)


def _default_cap() -> str:
    from fluxprobe.storage.pipeline import DEFAULT_MAX_FREQUENCIES  # deferred: fast CLI startup

    return f"{DEFAULT_MAX_FREQUENCIES:g}".replace("e+", "e")


#: ``%(cap)s`` in a ``--max-frequencies`` help: the one default cap (``1e10``) of the
#: command line and the daemon (:data:`storage.pipeline.DEFAULT_MAX_FREQUENCIES`)
DEFAULT_CAP = HelpText(_default_cap)


def si_float(text: str) -> float:
    """argparse type: a finite float such as ``3e6`` (SI floats)."""
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(x):
        raise argparse.ArgumentTypeError(f"not a finite number: {text!r}")
    return x


def positive_float(text: str) -> float:
    x = si_float(text)
    if x <= 0:
        raise argparse.ArgumentTypeError(f"must be positive: {text!r}")
    return x


def exact_seconds(text: str) -> Fraction:
    """argparse type: a positive time in seconds read exactly from its text.

    A decimal (``0.0000000000009094947017729282379150390625``, ``4e-12``) or a fraction of
    two decimals (``1/256e9``) becomes the exact :class:`fractions.Fraction` it writes,
    never a float: every digit given is kept.
    """
    from fluxprobe.probing.phase import parse_exact  # deferred: fast CLI startup

    try:
        x = parse_exact(text, name="time in seconds")
    except InputError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    if x <= 0:
        raise argparse.ArgumentTypeError(f"must be positive: {text!r}")
    return x


def seconds_float(text: str) -> float:
    """argparse type: a positive time in seconds (decimal or fraction text) as a float."""
    return float(exact_seconds(text))


def write_json(path: str | Path, data: dict[str, Any]) -> None:
    p = Path(path)
    if p.parent and not p.parent.exists():
        p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=1, allow_nan=False) + "\n")
    os.replace(tmp, p)


def read_frequencies(text: str) -> np.ndarray:
    """``--frequencies`` of ``probe`` and ``jobs submit``: a text file of frequencies (Hz),
    one per line (``#`` comments), or a comma list such as ``1234.5,50e3``.

    An existing file wins; otherwise the text must be a comma list of numbers.
    Returns float64[K].
    """
    import numpy as np  # deferred: fast CLI startup, heavy (numpy)

    from fluxprobe.probing.pipeline import parse_frequency_list  # deferred: fast CLI startup

    p = Path(text)
    if p.is_file():
        try:
            content = p.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            why = getattr(exc, "strerror", None) or str(exc)
            raise InputError(f"cannot read frequencies file {text!r}: {why}") from None
        return np.array(parse_frequency_list(content, what=str(text)))
    try:
        return np.array(parse_frequency_list(text, what="--frequencies", numbered=False))
    except InputError:
        if "," in text:
            raise
        raise InputError(
            f"cannot read frequencies file {text!r}: no such file (and not a comma list of "
            "frequencies)"
        ) from None


def load_stream(
    path: str,
    *,
    resolution_s: float | Fraction | str | None = None,
    exposure_s: float | Fraction | str | None = None,
    channel: int | None = None,
    pixel: int | None = None,
    announce: bool = True,
    chunk_photons: int | None = None,
) -> Stream:
    """Open a stream from ``.npy`` (ticks; resolution from ``--resolution`` or the sidecar
    ``.json`` that ``fluxprobe simulate`` writes), a PicoQuant file or a store.

    ``resolution_s`` and ``exposure_s`` are used exactly (give Fractions, see
    :func:`exact_seconds`); sidecar floats are read as their shortest decimals.  The
    stream's ``exposure_source`` says where its exposure came from (``"--exposure"``,
    ``"sidecar"``, the file's stop tag, ...).  With ``announce``, a stream that merges
    several detector channels (no ``channel``) says so in one line on stderr.
    ``chunk_photons``: the stream's chunk setting (:mod:`fluxprobe.probing.stream`); a
    ``.npy`` is memory-mapped and a store read chunk by chunk, never loaded whole.
    """

    from fluxprobe.probing.stream import Stream  # deferred: fast CLI startup

    p = Path(path)
    if not p.exists():
        raise InputError(f"no such file or store: {path!r}")
    if p.suffix.lower() == ".npy":
        meta = {}
        side = p.with_suffix(".json")
        if side.exists():
            try:
                meta = json.loads(side.read_text())
            except (OSError, ValueError):
                meta = {}
        res = resolution_s if resolution_s is not None else meta.get("resolution_s")
        if res is None:
            raise InputError(f"{path}: give --resolution SECONDS (the tick length)")
        from fluxprobe.storage.inputs import open_npy  # deferred: fast CLI startup

        exp = exposure_s if exposure_s is not None else meta.get("exposure_s")
        source = "--exposure" if exposure_s is not None else ("sidecar" if exp else None)
        try:  # memory-mapped: a stream longer than chunk_photons is read chunk by chunk
            return open_npy(p, res, exp, exposure_source=source, chunk_photons=chunk_photons)
        except StreamError as exc:
            raise StreamError(f"{path}: {exc}") from None
    try:
        from fluxprobe import storage  # deferred: fast CLI startup (storage pulls zarr)

        open_input = storage.open_input
    except (ImportError, AttributeError):
        raise InputError(f"{path!r}: unsupported input (expected a .npy file)") from None
    s = open_input(str(p), pixel=pixel, channel=channel, chunk_photons=chunk_photons)
    if resolution_s is not None or exposure_s is not None:
        s = Stream(
            s.source,
            resolution_s or s.resolution,
            exposure_s or s.exposure,
            exposure_source="--exposure" if exposure_s is not None else s.exposure_source,
            chunk_photons=s.chunk_photons,
        )
    present = s.channels_present()
    if announce and channel is None and present and len(present) > 1:
        per = s.channel_counts() or {}  # present: the stream has channels
        counts = [per[c] for c in present]
        sys.stderr.write(
            f"fluxprobe: merging detector channels {', '.join(map(str, present))} "
            f"({' + '.join(f'{int(n):,}' for n in counts)} photons); "
            "choose one with --channel N\n"
        )
    return s


class Progress:
    """A one-line progress bar with rate and ETA on stderr (off when not a terminal).

    Called as ``progress(done, total)``; the probing pipeline's units cover the whole run
    (frequencies scanned plus a share for fits and the dead-time solve), so 100 % means
    the result is ready, not only the scan.
    """

    def __init__(
        self, label: str, *, enabled: bool | None = None, unit: str | None = "freq"
    ) -> None:
        """``unit=None``: show the fraction and ETA without a rate."""
        self.label = label
        self.unit = unit
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self.t0 = time.monotonic()
        self.last = 0.0

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled or (self.last and not getattr(self, "_open", True)):
            return  # off, or already drawn complete
        now = time.monotonic()
        if now - self.last < 0.2 and done < total:
            return
        self.last = now
        el = max(now - self.t0, 1e-9)
        rate = done / el
        eta = (total - done) / rate if rate > 0 else float("inf")
        frac = done / total if total else 1.0
        bar = "#" * int(30 * frac)
        speed = f"{rate:9.3g} {self.unit}/s " if self.unit is not None else ""
        sys.stderr.write(f"\r{self.label} [{bar:<30}] {100 * frac:5.1f}% {speed}ETA {eta:6.1f} s")
        self._open = done < total
        if not self._open:
            sys.stderr.write("\n")
        sys.stderr.flush()

    def close(self) -> None:
        """End the line of a bar that did not reach its total (stopped, failed)."""
        if self.enabled and getattr(self, "_open", False):
            sys.stderr.write("\n")
            sys.stderr.flush()
            self._open = False
