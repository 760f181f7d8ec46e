"""Checks of a shown flux against the simulator's analytic flux (issue 24).

A pulse train's shown flux, over a few periods in the middle of the exposure, is checked
against the truth with the issue's thresholds (σ is the shown flux's own pointwise sd,
:meth:`FluxFunction.noise_sd`):

* off the pulses (farther than 2 shown FWHM from a pulse centre) within 5 % of the peak
  plus 4σ of the truth;
* nowhere below −(2 % of the peak + 4σ);
* the photons of each pulse (the integral over ±10 shown FWHM, at most ±0.45 period)
  within 5 % of the truth's;
* the FWHM at most 1.6× the wider of the true pulse and the band-limited one (the truth's
  own lines up to the band's FMAX, summed plainly);
* the mean within 2 % of the truth's.

"The peak" is the band-limited truth's (lower than the true peak of a pulse the band does
not resolve, so the thresholds are the stricter for it).
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np

from fluxprobe.probing.flux import FluxFunction


def sampled(flux: FluxFunction, t_end, n: int, *, sharp: bool = False):
    """``t = np.linspace(0, t_end, n)`` and φ(t): :meth:`FluxFunction.grid_values` (one NUFFT,
    O(K + n log n)) instead of the O(K·n) direct sum of ``evaluate(t)``, which for a
    10⁴-term low band at 2·10⁵ points took a minute (test_nlos checks the two agree)."""
    step = Fraction(repr(float(t_end))) / (n - 1)
    return np.arange(n) * float(step), flux.grid_values(0, step, n, sharp=sharp)


def fwhm(t, y) -> float:
    """FWHM of the highest peak of y(t) (linear interpolation at the half maximum)."""
    i = int(np.argmax(y))
    half = 0.5 * y[i]
    lo = i
    while lo > 0 and y[lo] > half:
        lo -= 1
    hi = i
    while hi < y.size - 1 and y[hi] > half:
        hi += 1

    def cross(a, b):
        return t[a] + (half - y[a]) * (t[b] - t[a]) / (y[b] - y[a])

    return float(cross(hi - 1, hi) - cross(lo, lo + 1))


def pulse_report(scene, flux: FluxFunction, *, period_s, fmax_hz, centre_s, n_periods=3):
    """Every measure of the module docstring on ``n_periods`` periods after ``centre_s``.

    Returns a dict of measures and a list of the failures (empty: all hold)."""
    n = 4000 * n_periods
    t = np.linspace(0.0, n_periods * period_s, n, endpoint=False)
    org = repr(float(centre_s))
    y = flux.evaluate(t, origin=org)
    sd = flux.noise_sd(t, origin=org, values=y)
    truth = np.asarray(scene.detected_flux(float(centre_s) + t), np.float64)
    dc_t, lines = scene.detected_lines(fmax_hz)
    bl = FluxFunction.from_lines(dc_t, lines).evaluate(t, origin=org)
    peak = float(bl.max())
    # pulse centres: the truth's maxima in each period
    per = n // n_periods
    centres = [int(np.argmax(truth[k * per : (k + 1) * per])) + k * per for k in range(n_periods)]
    w_shown = fwhm(t, y)
    dist = np.min(np.abs(t[:, None] - t[centres][None, :]), axis=1)
    dist = np.minimum(dist, period_s - dist)
    off = dist > 2.0 * w_shown
    rep = {
        "peak": peak,
        "min_over_peak": float(y.min() / peak),
        "worst_min_margin": float(np.min(y + 0.02 * peak + 4 * sd) / peak),
        "off_error_over_peak": float(np.max(np.abs(y - truth)[off]) / peak),
        "fwhm_shown": w_shown,
        "fwhm_true": fwhm(t, truth),
        "fwhm_band": fwhm(t, bl),
    }
    rep["fwhm_ratio"] = w_shown / max(rep["fwhm_true"], rep["fwhm_band"])
    dt = t[1] - t[0]
    ratios = []
    reach = min(10.0 * w_shown, 0.45 * period_s)
    for c in centres:
        d = np.abs(t - t[c])
        near = np.minimum(d, n_periods * period_s - d) < reach
        ratios.append(float(y[near].sum() * dt / (truth[near].sum() * dt)))
    rep["photons_ratio"] = ratios
    rep["mean_ratio"] = float(y.mean() / truth.mean())
    fails = []
    if np.any(off & (np.abs(y - truth) > 0.05 * peak + 4 * sd)):
        fails.append(f"off-pulse error {rep['off_error_over_peak']:.3f} of the peak (+4σ)")
    if np.any(y < -(0.02 * peak + 4 * sd)):
        fails.append(f"minimum {rep['min_over_peak']:.3f} of the peak, beyond 2 % + 4σ")
    if any(abs(r - 1) > 0.05 for r in ratios):
        fails.append(f"photons per pulse {ratios}")
    if rep["fwhm_ratio"] > 1.6:
        fails.append(f"FWHM {rep['fwhm_ratio']:.2f}x")
    if abs(rep["mean_ratio"] - 1) > 0.02:
        fails.append(f"mean {rep['mean_ratio']:.4f}")
    return rep, fails
