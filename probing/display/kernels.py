"""The non-negative kernels a display sums under (:mod:`probing.display`)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = ["KERNELS", "kernel_weights", "lattice_weights", "smoothing_weights"]

#: The kernels a display may use (``"sharp"``: weights 1, the plain sum).
KERNELS = ("fejer", "jackson", "sharp")


def kernel_weights(k: npt.ArrayLike, degree: int, kind: str = "fejer") -> np.ndarray:
    """Fourier weights ``w_k`` of a non-negative kernel of degree ``degree``.

    Parameters
    ----------
    k : int[...] or float[...]
        Harmonic (or grid) numbers ≥ 0; ``|k| > degree`` gets 0.
    degree : int
        K: the last non-zero weight.
    kind : {"fejer", "jackson", "sharp"}
        Fejér ``1 − |k|/(K+1)``; Jackson: the normalised square of Fejér's kernel of
        degree ``⌊K/2⌋`` (its coefficients the triangle convolved with itself, still a
        non-negative kernel, sharper tails, wider centre); sharp: 1 for ``|k| ≤ K``.
    """
    kk = np.abs(np.asarray(k, dtype=np.float64))
    big_k = int(degree)
    if kind == "sharp":
        return (kk <= big_k).astype(np.float64)
    if kind == "fejer":
        return np.clip(1.0 - kk / (big_k + 1.0), 0.0, 1.0)
    if kind == "jackson":
        n = big_k // 2 + 1
        j = np.arange(-(n - 1), n)
        tri = 1.0 - np.abs(j) / n
        c = np.convolve(tri, tri)
        mid = c.size // 2
        c = c / c[mid]
        idx = np.rint(kk).astype(np.int64)
        out = np.zeros(kk.shape)
        ok = idx <= mid
        out[ok] = c[mid + idx[ok]]
        return out
    raise ValueError(f"unknown kernel {kind!r}; use one of {KERNELS}")


def smoothing_weights(f_hz: npt.ArrayLike, cutoff_hz: float) -> np.ndarray:
    """A timescale's anti-aliasing as a non-negative kernel: ``max(0, 1 − f/f_c)``.

    The Fourier transform of ``f_c·sinc²(f_c·t)`` (≥ 0): smoothing a non-negative flux
    with it keeps it non-negative and keeps its mean, where dropping the components above
    ``f_c`` (a brick wall, a sinc kernel) rings."""
    f = np.abs(np.asarray(f_hz, dtype=np.float64))
    return np.clip(1.0 - f / float(cutoff_hz), 0.0, 1.0)


def lattice_weights(orders: npt.ArrayLike, kind: str = "fejer") -> np.ndarray:
    """Kernel weights of an image's shared frequency set (:mod:`probing.imaging`).

    Every pixel is probed at the lattice ``Σ_i n_i·F_i`` of its fundamentals, each
    harmonic up to its limit: complete combs, so the product of one kernel per fundamental,
    ``Π_i w(|n_i|, K_i)`` (K_i the highest order of F_i in the set), weights the Fourier
    coefficients of a non-negative kernel in the pixel's phases — frames of a video
    rendered from them are ≥ 0 (their mean over a frame is a further non-negative box).
    Rows not on the lattice (all orders 0: given frequencies) keep weight 1.

    Parameters
    ----------
    orders : int[K, F]
    kind : {"fejer", "jackson", "sharp"}
    """
    o = np.abs(np.asarray(orders, dtype=np.int64))
    if o.ndim != 2 or o.size == 0:
        return np.ones(o.shape[0] if o.ndim else 0)
    w = np.ones(o.shape[0])
    for i in range(o.shape[1]):
        top = int(o[:, i].max())
        if top > 0:
            w *= kernel_weights(o[:, i], top, kind)
    w[~np.any(o != 0, axis=1)] = 1.0
    return w
