"""Peak positions to a fraction of the scan step, and clear refusals."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from calibration.peaks import BASELINE_RTOL, PeakError, fit_peak

STEP = 0.2


def gaussian(x, centre, sigma=0.8, height=1e-5, baseline=0.0):
    return baseline + height * np.exp(-0.5 * ((x - centre) / sigma) ** 2)


@given(st.floats(-0.5, 0.5), st.floats(0.3, 1.0))  # the window is >= 3 σ
def test_a_gaussian_is_located_exactly_between_the_steps(centre, sigma):
    x = np.arange(-15, 16) * STEP
    p = fit_peak(x, gaussian(x, centre, sigma))
    # The baseline refinement stops once the baseline moves by <= BASELINE_RTOL·h (h = 1e-5),
    # converging ~10× a step, so it is then within ~BASELINE_RTOL·h of its limit (0 here); the
    # fitted tails' rounding gives as much (measured <= 1.2e-13·h on every CPU configuration,
    # issue 20). A baseline error δ moves the fitted logs by <= δ/(0.2 h) (the fit's lowest
    # point): 5e-13 relative, so the vertex by ~5e-13 σ and σ, height by ~5e-12. The bars
    # below are >= 2000× that (measured: 3e-14 on the position, 1e-13 relative on σ, height).
    assert p.position == pytest.approx(centre, abs=1e-9)
    assert p.sigma == pytest.approx(sigma, rel=1e-6) and p.height == pytest.approx(1e-5, rel=1e-6)
    assert abs(p.baseline) < 1e4 * BASELINE_RTOL * 1e-5


def test_noise_and_a_background_cost_a_small_fraction_of_the_step():
    rng = np.random.default_rng(0)
    x = np.arange(-15, 16) * STEP
    errors = [fit_peak(x, gaussian(x, 0.137, baseline=2e-7) + 1e-8 * rng.standard_normal(x.size)).position - 0.137
              for _ in range(50)]
    assert np.max(np.abs(errors)) < 0.01 * STEP * 5  # 1 % noise on the peak: < 0.01 deg


def test_unsorted_and_repeated_positions_are_fine():
    # read-back positions of a servo that stops on its ticks
    x = np.round(np.arange(-15, 16) * STEP / 0.088) * 0.088
    order = np.random.default_rng(1).permutation(x.size)
    p = fit_peak(x[order], gaussian(x, 0.05)[order])
    assert p.position == pytest.approx(0.05, abs=1e-9)


def test_a_peak_beyond_the_scan_says_which_end():
    x = np.arange(-15, 16) * STEP
    with pytest.raises(PeakError, match="still rise at the high end") as high:
        fit_peak(x, gaussian(x, 3.5))
    assert high.value.unbracketed == 1
    with pytest.raises(PeakError, match="still rise at the low end") as low:
        fit_peak(x, gaussian(x, -2.9))
    assert low.value.unbracketed == -1


def test_no_peak_and_a_too_coarse_scan_are_refused():
    rng = np.random.default_rng(2)
    x = np.arange(-15, 16) * STEP
    with pytest.raises(PeakError, match="no peak above the noise") as noise:
        fit_peak(x, 2e-13 + 2e-14 * rng.standard_normal(x.size))  # dark current: no mirror
    assert noise.value.unbracketed == 0
    with pytest.raises(PeakError, match=r"only 1 point\(s\) on the peak .*too coarse"):
        fit_peak(x, gaussian(x, 0.0, sigma=0.05))
    with pytest.raises(PeakError, match="non-finite"):
        fit_peak(x, np.where(x > 1, np.nan, gaussian(x, 0.0)))
    with pytest.raises(ValueError, match=">= 5 points"):
        fit_peak(x[:3], gaussian(x[:3], 0.0))
