"""How a result is shown, as RESULT.json records it (:mod:`probing.display`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Display"]


@dataclass
class Display:
    """How a result is shown: a weight per component and completion terms.

    Attributes
    ----------
    weights : float64[n]
        The kernel weight of every component (1: shown as fitted).
    variances : float64[n]
        Variance of every component's complex coefficient (photons²/s²), unweighted.
    dc_variance : float
        Variance of the dc (N/W²).
    extra_f, extra_c, extra_var : float64[e], complex128[e], float64[e]
        Completion terms (probed coefficients no component holds: a comb's missing
        harmonics, the low band's series), their coefficients *weighted*, and their
        weighted variances ``w²σ²``.
    groups : list of dict
        Every comb and low band and the kernel it got (see :func:`build_display`).
    comp_role, extra_role : int8[n], int8[e]
        0: a term of the sum; 1: also a term of the *envelope* (dc + the low band), which
        multiplies the modulated combs; 2: a modulated comb's term (shown as
        ``envelope·(1 + comb/dc)``, see :func:`build_display`).
    """

    weights: np.ndarray
    variances: np.ndarray
    dc_variance: float
    extra_f: np.ndarray
    extra_c: np.ndarray
    extra_var: np.ndarray
    groups: list
    comp_role: np.ndarray | None = None
    extra_role: np.ndarray | None = None

    def roles(self) -> tuple[np.ndarray, np.ndarray]:
        """``(comp_role, extra_role)``, zeros where not set."""
        cr = np.zeros(self.weights.size, np.int8) if self.comp_role is None else self.comp_role
        er = np.zeros(self.extra_f.size, np.int8) if self.extra_role is None else self.extra_role
        return np.asarray(cr, np.int8), np.asarray(er, np.int8)

    def record(self) -> dict:
        """JSON form (RESULT.json's ``display``)."""
        return {
            "weights": [float(f"{x:.6g}") for x in self.weights.tolist()],
            "variances": [float(f"{x:.6g}") for x in self.variances.tolist()],
            "dc_variance": float(self.dc_variance),
            "extra": {
                "frequency": self.extra_f.tolist(),
                "amplitude": (2.0 * np.abs(self.extra_c)).tolist(),
                "phase": np.angle(self.extra_c).tolist(),
                "variance": [float(f"{x:.6g}") for x in self.extra_var.tolist()],
                "role": self.roles()[1].tolist(),
            },
            "roles": self.roles()[0].tolist(),
            "groups": self.groups,
        }

    @classmethod
    def from_record(cls, rec: dict, n: int) -> Display:
        ex = rec.get("extra") or {}
        ef = np.asarray(ex.get("frequency", []), np.float64)
        ea = np.asarray(ex.get("amplitude", []), np.float64)
        ep = np.asarray(ex.get("phase", []), np.float64)
        w = np.asarray(rec.get("weights", np.ones(n)), np.float64)
        v = np.asarray(rec.get("variances", np.zeros(n)), np.float64)
        if w.size != n or v.size != n:
            raise ValueError(f"display record: {w.size} weights for {n} components")
        return cls(
            w,
            v,
            float(rec.get("dc_variance", 0.0)),
            ef,
            0.5 * ea * np.exp(1j * ep),
            np.asarray(ex.get("variance", np.zeros(ef.size)), np.float64),
            list(rec.get("groups", [])),
            np.asarray(rec.get("roles", np.zeros(n)), np.int8),
            np.asarray(ex.get("role", np.zeros(ef.size)), np.int8),
        )
