"""From arrivals to avalanches: non-paralyzable dead time with afterpulsing, across segments.

The SPAD fires on an arrival when it is armed; it is then blind for ``dead_time_s``.
With probability ``p`` a detection also releases a trapped carrier that fires the diode
again ``dead_time_s + Exp(τ)`` later (an *afterpulse*), if the diode is armed then; an
afterpulse can afterpulse in turn.  Without afterpulsing the kept detections are the
pointer chain of :func:`probing.simulate.deadtime.apply_dead_time` (vectorized).  With
it, the chain is followed exactly by an event loop that touches only what afterpulses
change: between afterpulses the old chain is copied in bulk, and after one it rejoins the
old chain as soon as both pick the same photon (coalescence, usually within a few dead
times).  The cost is O(N log N) plus a short Python step per afterpulse.

:class:`DetectorState` carries what the next generation segment needs (the last
detection and the afterpulses still pending), so a stream generated in segments is the
same process as one generated at once.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field

import numpy as np

from .deadtime import apply_dead_time

__all__ = ["DetectorState", "detect"]


@dataclass
class DetectorState:
    """Dead-time state at a segment boundary, times relative to the segment start (s)."""

    last_detection_s: float = -math.inf
    pending_afterpulses_s: list[float] = field(default_factory=list)

    def advance(self, seconds: float) -> None:
        """Re-express the state relative to an origin ``seconds`` later."""
        self.last_detection_s -= seconds
        self.pending_afterpulses_s = [a - seconds for a in self.pending_afterpulses_s]


def detect(
    t: np.ndarray,
    duration_s: float,
    dead_time_s: float,
    p_afterpulse: float,
    afterpulse_delay_s: float,
    rng: np.random.Generator,
    state: DetectorState | None = None,
) -> np.ndarray:
    """Detection times of one segment.

    Parameters
    ----------
    t : float64[N]
        Sorted arrival times in ``[0, duration_s)`` (s, relative to the segment).
    duration_s : float
        Segment length; afterpulses at or after it stay pending in ``state``.
    dead_time_s, p_afterpulse, afterpulse_delay_s : float
        Dead time, afterpulse probability per detection, mean afterpulse delay (s).
    rng : numpy Generator
    state : DetectorState, optional
        Carry-in from the previous segment; updated in place (relative to this segment's
        start; call ``state.advance(duration_s)`` before the next one).

    Returns
    -------
    float64[M]
        Sorted detection times (primary photons and afterpulses).
    """
    st = state if state is not None else DetectorState()
    d = float(dead_time_s)
    if st.last_detection_s > -math.inf:
        t = t[t >= st.last_detection_s + d]
    if p_afterpulse <= 0 and not st.pending_afterpulses_s:
        if d > 0 and t.size:
            t = t[apply_dead_time(t, d)]
        if t.size:
            st.last_detection_s = float(t[-1])
        return t
    return _with_afterpulses(t, duration_s, d, p_afterpulse, afterpulse_delay_s, rng, st)


def _with_afterpulses(
    t: np.ndarray,
    duration_s: float,
    d: float,
    p: float,
    tau: float,
    rng: np.random.Generator,
    st: DetectorState,
) -> np.ndarray:
    n = t.size
    keep = apply_dead_time(t, d) if (d > 0 and n) else np.ones(n, bool)
    chain = np.flatnonzero(keep)
    chain_t = t[chain]
    chain_pos = np.cumsum(keep) - 1  # position in `chain` of a chain member
    flag = rng.random(n) < p
    delay = np.zeros(n)
    delay[flag] = rng.exponential(tau, int(flag.sum()))
    flagged_pos = np.flatnonzero(flag[chain])
    pending = list(st.pending_afterpulses_s)
    heapq.heapify(pending)
    x = st.last_detection_s
    out: list[np.ndarray] = []
    k = int(np.searchsorted(t, x + d, side="left")) if x > -math.inf else 0
    while True:
        while pending and pending[0] < x + d:  # fell into the dead time: lost
            heapq.heappop(pending)
        a = pending[0] if pending else math.inf
        if k >= n and a >= duration_s:
            break
        if k < n and t[k] < a:
            if keep[k]:
                q = int(chain_pos[k])
                j = int(np.searchsorted(flagged_pos, q, side="left"))
                fpos = int(flagged_pos[j]) if j < flagged_pos.size else chain.size
                apos = int(np.searchsorted(chain_t, a, side="left")) - 1
                end = min(fpos, apos)
                out.append(chain_t[q : end + 1])
                x = float(chain_t[end])
                if end == fpos:
                    heapq.heappush(pending, x + d + float(delay[chain[end]]))
                k = int(chain[end + 1]) if end + 1 < chain.size else n
            else:
                x = float(t[k])
                out.append(t[k : k + 1])
                if flag[k]:
                    heapq.heappush(pending, x + d + float(delay[k]))
                k = int(np.searchsorted(t, x + d, side="left"))
        else:
            x = heapq.heappop(pending)
            out.append(np.array([x]))
            if rng.random() < p:
                heapq.heappush(pending, x + d + float(rng.exponential(tau)))
            k = int(np.searchsorted(t, x + d, side="left"))
    st.last_detection_s = x
    st.pending_afterpulses_s = sorted(pending)
    return np.concatenate(out) if out else np.zeros(0)
