"""The galvo interface: what every two-axis scan-mirror controller offers.

Angles are mechanical mirror angles in degrees (the beam turns by twice that).
:class:`drivers.galvo_serial.SerialGalvo` implements it over a serial line; the
simulated controller (:mod:`drivers.sim_galvo`) speaks the same protocol on a
pseudo-terminal, so both run the same driver code.
"""

from __future__ import annotations

import math
import numbers
from abc import ABC, abstractmethod
from dataclasses import dataclass

from fluxprobe.errors import InputError

__all__ = ["Galvo", "GalvoLimits"]


@dataclass(frozen=True)
class GalvoLimits:
    """Travel limits in degrees (inclusive)."""

    x_min_deg: float
    x_max_deg: float
    y_min_deg: float
    y_max_deg: float

    def __post_init__(self) -> None:
        vals = (self.x_min_deg, self.x_max_deg, self.y_min_deg, self.y_max_deg)
        if not all(math.isfinite(v) for v in vals):
            raise InputError(f"galvo limits must be finite, got {vals}")
        if self.x_min_deg >= self.x_max_deg or self.y_min_deg >= self.y_max_deg:
            raise InputError(f"galvo limits must have min < max, got {vals}")

    def contains(self, x_deg: float, y_deg: float) -> bool:
        return (
            self.x_min_deg <= x_deg <= self.x_max_deg and self.y_min_deg <= y_deg <= self.y_max_deg
        )

    def check(self, x_deg: float, y_deg: float) -> None:
        """Raise :class:`InputError` (one line) unless ``(x_deg, y_deg)`` is reachable."""
        for name, v in (("x_deg", x_deg), ("y_deg", y_deg)):
            if not isinstance(v, numbers.Real) or not math.isfinite(v):
                raise InputError(f"galvo target {name} must be a finite number, got {v!r}")
        if not self.contains(x_deg, y_deg):
            raise InputError(
                f"galvo target ({x_deg:g}, {y_deg:g}) deg is beyond the limits "
                f"x in [{self.x_min_deg:g}, {self.x_max_deg:g}], "
                f"y in [{self.y_min_deg:g}, {self.y_max_deg:g}] deg"
            )


class Galvo(ABC):
    """A two-axis galvo mirror controller.  Every wait has a timeout."""

    @abstractmethod
    def connect(self) -> None:
        """Open the link and read identity and limits."""

    @abstractmethod
    def identify(self) -> str:
        """The controller's identity string."""

    @abstractmethod
    def limits(self) -> GalvoLimits:
        """Travel limits."""

    @abstractmethod
    def move_to(self, x_deg: float, y_deg: float) -> None:
        """Start an absolute move; returns once the controller accepted it.

        Raises
        ------
        InputError
            Target beyond the limits (checked before anything is sent).
        """

    @abstractmethod
    def wait_settled(self, timeout_s: float = 1.0) -> None:
        """Wait until the mirrors have settled.

        Raises
        ------
        DeviceTimeout
            Not settled within ``timeout_s``.
        """

    @abstractmethod
    def position(self) -> tuple[float, float]:
        """Current angles ``(x_deg, y_deg)``."""

    @abstractmethod
    def close(self) -> None:
        """Release the link (idempotent)."""

    def move_and_settle(self, x_deg: float, y_deg: float, timeout_s: float = 1.0) -> None:
        """Move and wait until settled."""
        self.move_to(x_deg, y_deg)
        self.wait_settled(timeout_s)

    def __enter__(self) -> Galvo:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
