"""A result's display: its combs and low bands under their kernels (:mod:`probing.display`)."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from ..plan import DC_GUARD_BINS
from .combs import choose_comb_kernel, complete_comb, find_combs, membership_tolerance
from .kernels import kernel_weights
from .lowband import LowGroup, _grid_size, show_low_band
from .model import Display
from .noise import window_grid

#: member indices -> (harmonic frequencies -> (their coefficients, their variances))
_CombProbe = Callable[[np.ndarray], Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]]

__all__ = ["build_display", "display_of_result"]


def build_display(
    dc: float,
    freqs: npt.ArrayLike,
    coeffs: npt.ArrayLike,
    kinds: Iterable[str],
    variances: npt.ArrayLike,
    *,
    tol_hz: npt.ArrayLike,
    exposure_s: float,
    dc_variance: float,
    windows_s: npt.ArrayLike | None = None,
    edge_hz: float = 0.0,
    low_groups: Sequence[LowGroup] = (),
    comb_eligible: npt.ArrayLike | None = None,
    candidates: Iterable[float] = (),
    comb_probe: _CombProbe | None = None,
    max_terms: int = 40_000,
) -> Display:
    """The display of a result (module docstring).

    Parameters
    ----------
    dc : float
    freqs, coeffs, kinds : float64[n], complex128[n], list of str
        The components (Hz; ``C`` with the term ``2 Re(C e^{2πift})``; "line"/"continuum").
    variances : float64[n]
        Each coefficient's variance.
    tol_hz : float64[n]
        Harmonic-membership tolerance of every component (:func:`find_combs`).
    windows_s : float64[n] or float
        The window each component was fitted on (s; default the exposure).
    edge_hz : float
        The highest frequency probed (the bands' FMAX): combs are completed and tapered
        up to it, never beyond (0: to their extent only).
    exposure_s : float
        The window over which combs are checked.
    dc_variance : float
    low_groups : list of LowGroup
    comb_eligible : bool[n], optional
        Components that may belong to a comb (default: all but the low bands' continuum).
    candidates : iterable of float
        Fundamentals to try first.
    comb_probe : callable(member indices) -> (callable(freqs) -> (coeffs, variances)) or None
        How to probe a comb's missing harmonics (on the window of its members); None: no
        completion.
    max_terms : int
        Bound on the terms of the 2-D kernel of wandering combs (below).

    A comb whose power wanders (≥ 10 % of its power in sidebands, off h·f0: a pulsed
    source whose intensity fluctuates, the real T3 files) is the product of a slow
    envelope and a pulse shape; its harmonics' sum *added* to a low band shown apart goes
    below zero between the pulses wherever the envelope is below its mean.  Beside a low
    band on the same window such a comb is shown as that product: ``E(t)·(1 + P(t)/dc)``
    with ``E`` = dc + the low band's complete series (≥ 0) and ``P`` the comb's mean pulse
    shape, every harmonic 1…d probed at h·f0 under Fejér's kernel (``dc + P ≥ 0``, the
    photons folded on the period): ≥ 0 by construction, its sidebands those of the
    envelope, its mean over the window E's (the cross terms lie at h·f0 ± m/W, never near
    0).  (A 2-D kernel over every ``p(h·f0 + m/W)`` is the exact alternative; with the
    low band's resolution it needs ~10⁶ terms on the real files.)  Roles say which terms
    are the envelope and which the pulse (:class:`Display`).
    """
    f = np.asarray(freqs, np.float64)
    c = np.asarray(coeffs, np.complex128)
    var = np.asarray(variances, np.float64)
    kinds = list(kinds)
    if windows_s is None:
        windows_s = exposure_s
    n = f.size
    weights = np.ones(n)
    ex_f: list[np.ndarray] = []
    ex_c: list[np.ndarray] = []
    ex_v: list[np.ndarray] = []
    groups: list[dict] = []
    low_cont = np.zeros(n, bool)
    for g in low_groups:
        gi = np.asarray(g.idx, np.int64)
        low_cont[gi[[kinds[i] == "continuum" for i in gi.tolist()]]] = True
    for g in low_groups:
        # a low band's own lines belong to the low band where its series holds the whole
        # band, which judges them with the rest of its flux (a gated tone's sidebands form
        # spurious combs, each physically possible beside the dc alone, their sum not)
        if g.holds_whole(max_terms):
            gi = np.asarray(g.idx, np.int64)
            low_cont[gi[f[gi] * g.w_exact <= max_terms]] = True
    elig = ~low_cont if comb_eligible is None else np.asarray(comb_eligible, bool) & ~low_cont
    combs = find_combs(f, 2.0 * np.abs(c), tol_hz, candidates=candidates, eligible=elig)
    wins = np.broadcast_to(np.asarray(windows_s, np.float64), f.shape)
    comb2d = []
    ex_r: list = []
    comp_role = np.zeros(n, np.int8)
    tapered = np.zeros(n, bool)  # components a comb's kernel shows (not as fitted)
    for comb in combs:
        top = comb.top
        edge = int(math.floor(edge_hz / comb.f0 + 1e-9)) if edge_hz else 0
        degree_max = max(top, min(2 * top, edge)) if edge else top
        # every harmonic's own line (the strongest member within 1.5/W of h·f0) is put at
        # h·f0 exactly, its phase kept at the middle of its window: fitted one by one, the
        # harmonics' frequencies scatter by ~1/W and their sum stops being a pulse train
        # outside the window they were fitted on
        f_use, c_use = f.copy(), c.copy()
        snapped_list = []
        for h in np.unique(comb.harmonic).tolist():
            mem = comb.members[comb.harmonic == h]
            near = mem[np.abs(f[mem] - h * comb.f0) <= 1.5 / wins[mem]]
            if near.size:
                j = int(near[np.argmax(np.abs(c[near]))])
                c_use[j] = c[j] * np.exp(2j * np.pi * (f[j] - h * comb.f0) * wins[j] / 2.0)
                f_use[j] = h * comb.f0
                snapped_list.append(j)
        snapped = np.array(snapped_list, np.int64)
        # a comb whose power wanders (sidebands: members off h·f0) beside a low band on the
        # same window is shown as envelope × pulse shape (below)
        p_all = float(np.sum(np.abs(c[comb.members]) ** 2))
        p_side = p_all - float(np.sum(np.abs(c[snapped]) ** 2)) if snapped.size else p_all
        lg = next(
            (
                g
                for g in low_groups
                if g.kde is not None
                and abs(g.w - float(np.median(wins[comb.members]))) <= 1e-9 * g.w
            ),
            None,
        )
        if comb_probe is not None and lg is not None and p_side >= 0.1 * p_all and top >= 1:
            comb.side_share = p_side / p_all
            comb2d.append((comb, degree_max, edge, lg))
            tapered[comb.members] = True
            continue
        completed = 0
        if comb_probe is not None and top >= 1:
            probe = comb_probe(comb.members)
            if probe is not None:
                complete_comb(comb, degree_max, probe)
                completed = int(comb.extra_h.size)
        kind, deg, m_sharp, m_shown, sd = choose_comb_kernel(
            comb, c_use, f_use, dc, var, exposure_s, edge=edge
        )
        rec: dict[str, Any] | None  # a comb's here, a low band's (or None) below
        rec = {
            "kind": "comb",
            "f0": comb.f0,
            "harmonics": top,
            "band_edge_harmonic": edge,
            "n_components": int(comb.members.size),
            "completed": completed,
            "kernel": kind,
            "degree": int(deg),
            "min_sharp_over_dc": m_sharp / dc if dc > 0 else 0.0,
            "min_over_dc": m_shown / dc if dc > 0 else 0.0,
            "noise_sd": sd,
        }
        groups.append(rec)
        if kind == "sharp":
            continue
        tapered[comb.members] = True
        weights[comb.members] = kernel_weights(comb.harmonic, deg, kind)
        if snapped.size:
            ws = weights[snapped]
            ok = ws > 0
            ex_f.append(f_use[snapped][ok])
            ex_c.append((ws * c_use[snapped])[ok])
            ex_v.append((ws**2 * var[snapped])[ok])
            ex_r.append(np.zeros(int(ok.sum()), np.int8))
            weights[snapped] = 0.0
        if comb.extra_h.size:
            we = kernel_weights(comb.extra_h, deg, kind)
            ok = we > 0
            ex_f.append(comb.extra_h[ok] * comb.f0)
            ex_c.append(we[ok] * comb.extra_c[ok])
            ex_v.append(we[ok] ** 2 * np.asarray(comb.extra_var)[ok])
            ex_r.append(np.zeros(int(ok.sum()), np.int8))
            # a low band's continuum coefficient at a completed harmonic is the same
            # coefficient probed again: the comb's term replaces it (else it counts twice)
            w_c = float(np.median(wins[comb.members]))
            hx = comb.extra_h * comb.f0
            twin = low_cont & (weights > 0)
            twin &= np.min(np.abs(f[:, None] - hx[None, :]), axis=1) <= 1.5 / w_c
            weights[twin] = 0.0
            tapered[twin] = True
    lines = np.array([k != "continuum" for k in kinds], bool)
    n_comb_ex = len(ex_r)  # the completion terms so far are the combs'
    for g in low_groups:
        mine2d = [x for x in comb2d if x[3] is g]
        rec, extras = show_low_band(
            g,
            dc=dc,
            freqs=f,
            coeffs=c,
            variances=var,
            lines=lines,
            weights=weights,
            tapered=tapered,
            comp_role=comp_role,
            dc_variance=dc_variance,
            max_terms=max_terms,
            modulated=bool(mine2d),
        )
        if rec is None:
            continue
        groups.append(rec)
        for xf, xc, xv, xr in extras:
            ex_f.append(xf)
            ex_c.append(xc)
            ex_v.append(xv)
            ex_r.append(xr)
        if rec.get("lines") == "times the combs" and not comb2d:
            # the lone lines and the band's scattered continuum (false alarms), as fitted,
            # times dc + the combs as shown (their terms: the envelope's, role 1)
            mine = np.zeros(n, bool)
            mine[np.asarray(g.idx, np.int64)] = True
            lone = np.flatnonzero((lines | mine) & (weights > 0) & ~tapered)
            cm = np.flatnonzero((weights > 0) & tapered)
            w_x = float(exposure_s)
            env_f = np.concatenate([f[cm], *ex_f[:n_comb_ex]])
            env_c = np.concatenate([weights[cm] * c[cm], *ex_c[:n_comb_ex]])
            scale, m_prod, m_env = _lines_times_combs(
                dc, f[lone] * w_x, weights[lone] * c[lone], env_f * w_x, env_c
            )
            comp_role[cm] = 1
            for i in range(n_comb_ex):
                ex_r[i] = np.ones_like(ex_r[i])
            ws = weights[lone] * scale
            weights[lone] = 0.0
            ex_f.append(f[lone])
            ex_c.append(ws * c[lone])
            ex_v.append(ws**2 * var[lone])
            ex_r.append(np.full(lone.size, 2, np.int8))
            rec.update(
                kernel="as fitted, times the combs (envelope x lines)",
                lines_times_combs=int(lone.size),
                line_scale=scale,
                min_over_dc=m_prod / dc if dc > 0 else 0.0,
                min_envelope_over_dc=m_env / dc if dc > 0 else 0.0,
            )
        elif rec.get("lines") == "times the combs":  # the combs are already an envelope's
            rec["lines"] = "added"

    for comb, d, edge, _g in comb2d:
        # the comb's mean pulse shape: every harmonic 1…d probed at h·f0 over the window
        # (the photons folded on the period), under Fejér's kernel: 1 + comb/dc ≥ 0
        hh = np.arange(1, d + 1)
        assert comb_probe is not None  # comb2d holds combs only with it
        probe = comb_probe(comb.members)
        pc, pv = probe(hh * comb.f0)
        wgt = kernel_weights(hh, d, "fejer")
        ok = wgt > 0
        ex_f.append((hh * comb.f0)[ok])
        ex_c.append((wgt * pc)[ok])
        ex_v.append((wgt**2 * pv)[ok])
        ex_r.append(np.full(int(ok.sum()), 2, np.int8))
        weights[comb.members] = 0.0
        groups.append(
            {
                "kind": "comb",
                "f0": comb.f0,
                "harmonics": comb.top,
                "band_edge_harmonic": edge,
                "n_components": int(comb.members.size),
                "completed": int(ok.sum()),
                "kernel": "fejer, times the low band (envelope x pulse)",
                "degree": int(d),
                "sideband_share": float(comb.side_share),
                "noise_sd": math.sqrt(float(np.sum(2.0 * wgt**2 * pv))),
            }
        )

    def cat(xs: list[np.ndarray], dt: npt.DTypeLike) -> np.ndarray:
        return np.concatenate(xs).astype(dt) if xs else np.zeros(0, dt)

    return Display(
        weights,
        var,
        float(dc_variance),
        cat(ex_f, np.float64),
        cat(ex_c, np.complex128),
        cat(ex_v, np.float64),
        groups,
        comp_role,
        cat(ex_r, np.int8),
    )


def _lines_times_combs(
    dc: float,
    line_x: npt.ArrayLike,
    line_z: npt.ArrayLike,
    env_x: npt.ArrayLike,
    env_z: npt.ArrayLike,
) -> tuple[float, float, float]:
    """The scale of lone lines that no series can hold, shown times the combs:
    ``E(t)·(1 + s·L(t)/dc)``.

    ``E`` is dc plus every comb as shown (completed and tapered: ≥ 0, the photons folded
    on each period; terms at grid ``env_x``, coefficients ``env_z``), ``L`` the lone
    lines' sum (``line_x``, ``line_z``) and ``s = min(1, dc/max(−L))`` on the window's
    grid (16 points per period of the fastest line), so ``1 + s·L/dc ≥ 0`` there and the
    product is ≥ 0 wherever E is.  The lines are modulations of the pulse trains' light:
    where no comb has light (between a projector's frames) they no longer ring.  Its
    mean is E's, up to the cross terms of lines and harmonics (> 1/W apart).  Returns
    ``(s, min of the product, min of E)`` on that grid."""
    x = np.asarray(line_x, np.float64)
    top = float(max(x.max() if x.size else 0.0, np.max(env_x, initial=0.0)))
    n = _grid_size(int(math.ceil(top)))
    lsum = window_grid(0.0, (), x, line_z, n=n)
    low = float(-lsum.min())
    s = min(1.0, dc / low) if low > 0 and dc > 0 else 1.0
    env = window_grid(dc, (), env_x, env_z, n=n)
    return s, float((env * (1.0 + s * lsum / dc)).min()) if dc > 0 else 0.0, float(env.min())


def _spec_fmin(spec: object) -> float:
    try:
        return float(str(spec).split(":")[0])
    except ValueError:
        return math.inf


def display_of_result(result: dict) -> Display:
    """A RESULT.json's display: its ``display`` record, or one built from its components
    alone (no photons: combs are not completed, the low band is shown as fitted)."""
    comps = result.get("components", [])
    n = len(comps)
    rec = result.get("display")
    if isinstance(rec, dict) and "weights" in rec:
        return Display.from_record(rec, n)

    bands = result.get("bands") or []
    exposure = float(result.get("exposure", 1.0))
    n_ts = float(result.get("n_timestamps", 0) or 0)
    dc_var = n_ts / exposure**2
    f = np.array([c["frequency"] for c in comps], np.float64)
    cc = np.array([0.5 * c["amplitude"] * np.exp(1j * c["phase"]) for c in comps], complex)
    kinds = [c.get("kind", "line") for c in comps]
    wins = np.full(n, exposure)
    var = np.full(n, dc_var)
    low: dict[float, list[int]] = {}
    alphas: dict[float, float] = {}
    for i, c in enumerate(comps):
        b = c.get("band")
        if isinstance(b, int) and 0 <= b < len(bands):
            bd = bands[b]
            w = float(bd.get("window", exposure))
            wins[i] = w
            var[i] = float(bd.get("n_timestamps", n_ts)) / w**2
            if _spec_fmin(bd.get("spec", "inf")) * w < DC_GUARD_BINS:
                low.setdefault(w, []).append(i)
                alphas[w] = max(alphas.get(w, 0.0), float(bd.get("alpha", 1e-6)))
    groups = [
        LowGroup(np.array(ix, np.int64), w, w, alphas[w], float(var[ix[0]]))
        for w, ix in low.items()
    ]
    cands = [
        float(x["frequency"])
        for x in ((result.get("adaptive") or {}).get("fundamentals") or [])
        if isinstance(x, dict) and "frequency" in x
    ]
    return build_display(
        float(result["dc"]),
        f,
        cc,
        kinds,
        var,
        tol_hz=membership_tolerance(f, wins),
        exposure_s=exposure,
        dc_variance=dc_var,
        windows_s=wins,
        edge_hz=max([float(b.get("fmax", 0.0)) for b in bands], default=0.0),
        low_groups=groups,
        candidates=cands,
    )
