"""Sub-step peak positions from a scan: a parabola fitted to the log of the readings.

Near its maximum a specular lobe seen through a round aperture is close to a Gaussian, whose
log is exactly a parabola; fitting ``log(y − baseline)`` with weights ∝ (y − baseline)
(constant absolute noise becomes a relative one in the log) locates the vertex to a small
fraction of the step (Caruana et al. 1986, "Fast algorithm for the resolution of spectra").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .files import CalibrationError

#: A peak must stand this many noise sigmas above the wings to be called a peak.
MIN_SNR = 10.0
#: Baseline refinements (each removes the fitted peak's tails from the wings; a Gaussian on
#: a constant converges linearly, by ~10x per step when the window is >= 3 σ).
_BASELINE_ITERATIONS = 40
#: The refinement stops once the baseline moves by at most this fraction of the peak height.
BASELINE_RTOL = 1e-13


class PeakError(CalibrationError):
    """No usable peak in a scan. ``unbracketed`` is -1 / +1 when the readings still rise at
    the low / high end of the scan (the peak lies beyond it: scan elsewhere), else 0."""

    def __init__(self, message: str, unbracketed: int = 0):
        self.unbracketed = unbracketed
        super().__init__(message)


@dataclass(frozen=True)
class Peak:
    """A fitted peak: ``position`` (same unit as the scan positions), ``height`` above the
    baseline, ``sigma`` (the Gaussian width), ``baseline`` and the number of points used."""

    position: float
    height: float
    sigma: float
    baseline: float
    points: int


def fit_peak(positions, readings, fraction: float = 0.2) -> Peak:
    """The peak of one scan.

    Parameters
    ----------
    positions : array (N,)
        Scan positions (e.g. read-back joint angles, deg; sorted here).
    readings : array (N,)
        Detector readings (any unit; finite).
    fraction : float
        Points above this fraction of the peak height enter the fit (contiguous around the
        maximum). Heights are over the baseline: the median of the other points once the
        fitted peak's tails are taken out of them.

    Raises
    ------
    PeakError
        Non-finite readings, the peak at an end of the scan (``unbracketed`` says which),
        no peak above the noise, fewer than 3 points on the peak (steps too coarse).
    """
    x = np.asarray(positions, dtype=float)
    y = np.asarray(readings, dtype=float)
    if x.ndim != 1 or x.shape != y.shape or x.size < 5:
        raise ValueError(f"fit_peak: expected two equal 1-D arrays of >= 5 points, got shapes {x.shape} and {y.shape}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise PeakError("scan holds non-finite readings")
    order = np.argsort(x, kind="stable")  # read-back positions of a quantized servo may repeat
    x, y = x[order], y[order]
    if not x[-1] > x[0]:
        raise ValueError("fit_peak: the positions do not span an interval")
    if not 0 < fraction < 1:
        raise ValueError(f"fit_peak: fraction {fraction!r} must lie in (0, 1)")
    i = int(np.argmax(y))
    top = y[i]
    # first baseline (dark current, stray light): the far wings, below a quarter of the fit
    # fraction; then refined with the fitted peak's own tails taken out of the wings
    lo = y.min()
    far = y < lo + 0.25 * fraction * (top - lo)
    baseline = float(np.median(y[far])) if far.sum() >= 3 else float(lo)
    h = top - baseline
    # noise from each point's departure from its neighbours' mean (a well-sampled peak is
    # locally straight over most of the scan; for white noise σ_e = σ √1.5), so that pure
    # noise is called what it is before anything else
    e = y[1:-1] - 0.5 * (y[:-2] + y[2:])
    step_noise = 1.4826 * float(np.median(np.abs(e - np.median(e)))) / np.sqrt(1.5)
    if not top - float(np.median(y)) > MIN_SNR * step_noise + 1e-12 * max(abs(top), np.finfo(float).tiny):
        raise PeakError(f"no peak above the noise (max {top:.4g}, median {float(np.median(y)):.4g}, noise "
                        f"{step_noise:.3g}, expected >= {MIN_SNR:g} sigma)")
    if i == 0 or y[0] - baseline >= fraction * h:
        raise PeakError(f"the readings still rise at the low end of the scan ({x[0]:g})", -1)
    if i == x.size - 1 or y[-1] - baseline >= fraction * h:
        raise PeakError(f"the readings still rise at the high end of the scan ({x[-1]:g})", +1)
    for _ in range(_BASELINE_ITERATIONS):
        h = top - baseline
        above = y - baseline >= fraction * h
        a, b = i, i
        while a > 0 and above[a - 1]:
            a -= 1
        while b < x.size - 1 and above[b + 1]:
            b += 1
        if b - a + 1 < 3:
            raise PeakError(f"only {b - a + 1} point(s) on the peak (expected >= 3): the scan step "
                            f"{float(np.median(np.diff(x))):g} is too coarse for a peak this narrow")
        xs, ys = x[a:b + 1] - x[i], y[a:b + 1] - baseline
        c2, c1, c0 = np.polyfit(xs, np.log(ys), 2, w=ys / h)
        if not c2 < 0:
            raise PeakError("the readings around the maximum do not form a peak (log-parabola not concave)")
        vertex = -c1 / (2 * c2)
        height = float(np.exp(c0 - c1 * c1 / (4 * c2)))  # the parabola's top, not the highest sample
        tails = height * np.exp(c2 * (x - x[i] - vertex) ** 2)
        wings = np.r_[y[:a], y[b + 1:]] - np.r_[tails[:a], tails[b + 1:]]
        if wings.size < 3:
            break
        new = float(np.median(wings))
        if abs(new - baseline) <= BASELINE_RTOL * h:
            break
        baseline = new
    noise = 1.4826 * float(np.median(np.abs(wings - np.median(wings)))) if wings.size >= 3 else 0.0
    tiny = 1e-12 * max(abs(top), abs(baseline), np.finfo(float).tiny)
    if not height > MIN_SNR * noise + tiny:
        raise PeakError(f"no peak above the noise (max {top:.4g} over a baseline {baseline:.4g}, noise {noise:.3g}, "
                        f"expected >= {MIN_SNR:g} sigma)")
    if not xs[0] <= vertex <= xs[-1]:
        raise PeakError(f"the fitted peak {x[i] + vertex:g} lies outside the points around the maximum")
    sigma = float(np.sqrt(-1.0 / (2 * c2)))
    return Peak(float(x[i] + vertex), height, sigma, baseline, b - a + 1)
