"""What a user is shown: a flux that light could make (DESIGN.md, "What a user is shown").

Modules: :mod:`.kernels` (the kernels), :mod:`.combs`, :mod:`.lowband`, :mod:`.noise`
(pointwise sd, grids, the plot's timescales), :mod:`.model` (:class:`Display`, RESULT.json's
``display``) and :mod:`.build` (:func:`build_display`, :func:`display_of_result`).

The components of a result are unbiased estimates (:mod:`probing.components`); their plain
sum — the *sharp* reconstruction — is the band-limited flux, and a band limit rings: a
15–30 ps pulse probed to 5 GHz is a sinc that dips to −0.19 of its peak.  The flux shown
is instead a sum under a **non-negative kernel**.  The photons form a non-negative measure
μ and the probed values are its Fourier coefficients, so

    ``dc + Σ_{1≤|k|≤K} w_k p_k e^{2πikx} = ∫ F(x − u) dμ(u) ≥ 0``

whenever ``w`` are the Fourier coefficients of a non-negative kernel ``F`` (Fejér's
triangle ``w_k = 1 − k/(K+1)``, or Jackson's, its square) and the sum runs over *all*
coefficients up to K.  Two places of a result are such series:

* **a comb** (a pulse train): its harmonics ``p(h·f0)`` are the Fourier series of the
  photons folded on the period 1/f0.  The comb is completed — every harmonic 1…K that no
  component holds is probed (:func:`complete_comb`) — and tapered.  The degree chosen is
  the sharpest that the comb needs: the plain sum when it does not dip below zero beyond
  its noise (a scene of tones or well-separated lines is never blurred), else Fejér at
  4K, 2K, then K (non-negative by construction once complete), then Jackson at K
  (:func:`choose_comb_kernel`; measured over one period at several times of the window);
* **the low band** (a band from DC: blinking, drift), :func:`show_low_band`: as fitted
  where that stays above its noise; else its continuum is replaced by the Fejér series of
  *every* coefficient ``m/W``, ``1 ≤ m ≤ K``, of the photons (:func:`low_band_kde`, a
  kernel density estimate at the continuum's own resolution W/K, K =
  :func:`continuum_extent`), its lines added as fitted (their lobes removed from the
  series) where that stays above their own noise; else the lines are left in the series
  — the *pure* Fejér series of the photons' exact coefficients, of degree up to 2K so
  that they keep half their amplitude, ≥ 0 by construction — and the lines beyond it are
  added, or, where they would ring, shown as the series times ``1 + L(t)/dc`` (L their
  sum, ``Σ|a| ≤ dc``).  Fitted lines of constant amplitude *added* to a series are not
  ≥ 0: where the flux is ~0 (between the bead bursts of a confocal scan) they ring.

* **a comb whose power wanders** (sidebands), beside a low band: shown as the product of
  the low band's complete series (its envelope, ≥ 0) and the comb's complete Fejér fold
  (its mean pulse shape, ≥ 0) — see :func:`build_display`;
* **lone lines that no series can reach** (a scattered low band too wide to be held
  whole: the NLOS video's 0–5 MHz over 12 ms), where as fitted they dip below their
  noise: shown times the combs, ``E(t)·(1 + s·L(t)/dc)`` with E = dc + the combs as shown
  (≥ 0) and s = min(1, dc/max(−L)) on the window's grid.

Isolated lines and everything else keep weight 1.  Nothing is clipped; the mean over the
window is unchanged (every weight multiplies a term of zero mean over the window, or a
line, unchanged).  The unbiased components stay as they are in RESULT.json; the display
is recorded beside them (:meth:`Display.record`): the kernel of every group with its
degree, the weight of every component, the completion terms, the noise.

Noise.  A term ``2 Re(w C e^{2πift})`` whose coefficient has variance ``σ² = N/W²``
(Proposition 4; times the band's noise scale behind a dead time) adds ``2w²σ²`` to the
variance of the sum (the terms on one window's grid are uncorrelated).  That white
variance is the flux's noise where the flux is at its mean; pointwise, a Poisson
measure's kernel estimate has variance ``∫φ(u)k(t−u)²du ≈ φ(t)∫k²``, so the shown sd is
``sqrt(white · max(φ_shown(t), white/dc)/dc)`` (:func:`pointwise_sd`; it over-states the
noise in the tails of a pulse, where ``k²`` falls faster than ``k``).  The floor
``white/dc`` is the flux at which the kernel holds one photon (``white/dc = Σw²/W``, the
inverse of the kernel's effective width): below it the photons cannot tell the flux from
zero, and the sd stays at that of one photon under the kernel, ``white/dc``, instead of
vanishing where the estimate is ~0.
"""

from __future__ import annotations

from .build import build_display, display_of_result
from .combs import (
    Comb,
    choose_comb_kernel,
    comb_top,
    complete_comb,
    find_combs,
    membership_tolerance,
)
from .kernels import KERNELS, kernel_weights, lattice_weights, smoothing_weights
from .lowband import LowGroup, continuum_extent, low_band_kde, show_low_band
from .model import Display
from .noise import above_noise, pointwise_sd, shown_timescales, timescale_windows, window_grid

__all__ = [
    "KERNELS",
    "Comb",
    "Display",
    "LowGroup",
    "above_noise",
    "build_display",
    "choose_comb_kernel",
    "comb_top",
    "complete_comb",
    "continuum_extent",
    "display_of_result",
    "find_combs",
    "kernel_weights",
    "lattice_weights",
    "low_band_kde",
    "membership_tolerance",
    "pointwise_sd",
    "show_low_band",
    "shown_timescales",
    "smoothing_weights",
    "timescale_windows",
    "window_grid",
]
