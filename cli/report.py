"""Text reports of a RESULT.json: the strongest components as a short table."""

from __future__ import annotations

import math

__all__ = ["component_table"]


def component_table(result: dict, limit: int = 10) -> str:
    """The ``limit`` strongest components of a result, strongest first, as aligned text.

    A header line gives dc, the exposure and where it came from, and the channels; each row
    the frequency (Hz), amplitude (photons/s), amplitude/dc, phase (rad) and, for scanned
    bands, the amplitude over the band's CFAR threshold (the detection's margin).
    """
    comps = sorted(result.get("components", []), key=lambda c: -c["amplitude"])
    dc = float(result.get("dc", math.nan))
    ch = result.get("channels")
    head = (
        f"dc {dc:.6g} photons/s over {result.get('exposure', math.nan):.6g} s "
        f"(exposure from {result.get('exposure_source') or 'unknown'}), "
        f"{result.get('n_timestamps', 0):,} photons, channels "
        f"{', '.join(map(str, ch)) if ch else 'not recorded'}"
    )
    if not comps:
        return head + "\nno components"
    bands = result.get("bands", [])
    rows = [("#", "frequency (Hz)", "amplitude (ph/s)", "ampl/dc", "phase (rad)", "ampl/thr")]
    for k, c in enumerate(comps[:limit], 1):
        b = c.get("band")
        thr = bands[b].get("threshold") if isinstance(b, int) and b < len(bands) else None
        rows.append(
            (
                str(k),
                f"{c['frequency']:.10g}",
                f"{c['amplitude']:.5g}",
                f"{c['amplitude'] / dc:.3g}" if dc > 0 else "-",
                f"{c['phase']:+.4f}",
                f"{c['amplitude'] / thr:.3g}" if thr else "-",
            )
        )
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(v.rjust(w) for v, w in zip(r, widths)) for r in rows]
    more = len(comps) - limit
    tail = [f"... and {more} weaker components"] if more > 0 else []
    return "\n".join([head, *lines, *tail])
