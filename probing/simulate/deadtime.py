"""Non-paralyzable dead time, vectorized.

A SPAD that fires at τ is blind until τ + d; photons in between are lost and do not extend
the blind interval.  The kept detections are the chain ``i₀ = 0, i_{k+1} = next(i_k)`` with
``next(i) = first j with t_j ≥ t_i + d`` — a pointer chase.  We evaluate it without a Python
loop per photon by pointer doubling: with ``J_0 = next`` and ``J_{l+1} = J_l ∘ J_l``, the
chain is ``{0} ∪ J_{L−1}({0}) ∪ …`` expanded level by level from the top, O(N log N) work in
numpy, in blocks so that memory stays O(block · log block).
"""

from __future__ import annotations

import numpy as np

__all__ = ["apply_dead_time"]

_BLOCK = 1 << 20


def _chain(nxt: np.ndarray) -> np.ndarray:
    """Indices reachable from 0 by following ``nxt`` (values == len(nxt) mean 'beyond')."""
    n = nxt.size
    sentinel = n
    j = np.append(nxt, sentinel).astype(np.int64)  # j[sentinel] = sentinel
    levels = [j]
    while (1 << len(levels)) <= n:
        prev = levels[-1]
        levels.append(prev[prev])
    nodes = np.zeros(1, dtype=np.int64)
    for lv in reversed(levels):
        nodes = np.unique(np.concatenate([nodes, lv[nodes]]))
    return nodes[nodes < sentinel]


def apply_dead_time(t: np.ndarray, dead_time: float) -> np.ndarray:
    """Boolean mask of detections that survive a non-paralyzable dead time.

    Parameters
    ----------
    t : float64[N] or int64[N]
        Sorted arrival times (any unit).
    dead_time : float
        Dead time in the same unit; ≤ 0 keeps everything.

    Returns
    -------
    bool[N]
        True for detected photons.
    """
    t = np.asarray(t)
    n = t.size
    keep = np.zeros(n, dtype=bool)
    if n == 0:
        return keep
    if dead_time <= 0:
        keep[:] = True
        return keep
    start = 0
    while start < n:
        stop = min(n, start + _BLOCK)
        seg = t[start:stop]
        nxt = np.searchsorted(seg, seg + dead_time, side="left")
        nodes = _chain(nxt)
        keep[start + nodes] = True
        last = seg[nodes[-1]]
        # the next block starts at the first photon after the last detection's dead time
        start = start + int(np.searchsorted(seg, last + dead_time, side="left"))
        if start < stop:  # pragma: no cover - cannot happen: chain ends past the block
            raise AssertionError("dead-time chain ended inside its block")
        if stop < n and start == stop:
            start = stop + int(np.searchsorted(t[stop:], last + dead_time, side="left"))
    return keep
