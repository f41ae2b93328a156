"""The lamp-drift model (calibration.drift): a warm-up followed by the spline and flagged by the
line, the calibration file, white references it cannot use. Against a simulated campaign whose
lamp drifts: test_radiometric_references.py."""

import logging

import numpy as np
import pytest

from calibration.drift import fit_drift, load_drift, save_drift
from calibration.files import CalibrationError


def test_a_warm_up_is_followed_by_the_spline_and_flagged_by_the_line(caplog):
    # synthetic whites: a lamp 3 % short at switch-on, warming with tau = 10 min, 0.02 % noise
    t = np.arange(0.0, 7200.0, 120.0)
    truth = 1e-7 * (1 - 0.03 * np.exp(-t / 600.0))
    rng = np.random.default_rng(0)
    readings = truth[:, None] * (1 + 2e-4 * rng.standard_normal((len(t), 4)))
    with caplog.at_level(logging.WARNING, logger="calibration.radiometric"):
        line = fit_drift(t, readings, model="linear")
    assert "not linear" in caplog.text and line.chi2_red > 100
    spline = fit_drift(t, readings, model="spline")
    assert spline.chi2_red < 2.0
    dense = np.linspace(0, t.max(), 200)
    model_truth = 1e-7 * (1 - 0.03 * np.exp(-dense / 600.0))
    value, sem = spline.at(dense)
    assert np.abs(value / model_truth - 1).max() < 1.5e-3  # worst at the start, where it bends most
    assert spline.peak_to_peak_percent == pytest.approx(100 * np.ptp(truth) / truth.mean(), rel=0.03)
    assert np.all(sem > 0) and np.all(sem < 1e-3 * value)


def test_drift_files_round_trip(tmp_path):
    t = np.linspace(0, 3600, 12)
    readings = (1 + 0.01 * t / 3600 + 1e-3 * np.sin(t / 500))[:, None] * np.array([1.0, 1.0002, 0.9998])
    for model in ("linear", "spline"):
        drift = fit_drift(t, readings, model=model)
        back = load_drift(save_drift(drift, tmp_path / model).path)
        probe = np.linspace(-100, 3700, 9)
        assert np.allclose(back.at(probe)[0], drift.at(probe)[0], rtol=1e-12)
        assert np.allclose(back.at(probe)[1], drift.at(probe)[1], rtol=1e-9)
        assert back.drift_percent_per_h == pytest.approx(drift.drift_percent_per_h)


def test_saturated_and_too_few_white_references_are_clear_errors():
    t = [0.0, 60.0, 120.0]
    with pytest.raises(CalibrationError, match=r"white #1 at t = 60.0 s.*saturated or over range"):
        fit_drift(t, [[1e-7], [9.9e37], [1e-7]])
    with pytest.raises(CalibrationError, match=r"white #2 at t = 120.0 s.*saturated or over range"):
        fit_drift(t, [[1e-7], [1e-7], [np.nan]])
    with pytest.raises(CalibrationError, match="1 white reference.*at least 2"):
        fit_drift([0.0], [[1e-7]])
    with pytest.raises(CalibrationError, match="3 white reference.*spline drift model needs at least 5"):
        fit_drift(t, [[1e-7]] * 3, model="spline")
    with pytest.raises(CalibrationError, match="reads -1e-12 A: expected a positive signal"):
        fit_drift(t, [[1e-7], [-1e-12], [1e-7]], unit="A")
    with pytest.raises(CalibrationError, match="every white reference was taken at t = 5 s"):
        fit_drift([5.0, 5.0], [[1e-7], [1e-7]])


def test_the_line_is_the_weighted_least_squares_line_and_extrapolates():
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 3600.0, 20)
    readings = (1e-7 * (1 + 0.02 * t / 3600))[:, None] * (1 + 1e-3 * rng.standard_normal((20, 5)))
    y, sem = readings.mean(axis=1), readings.std(axis=1, ddof=1) / np.sqrt(5)
    drift = fit_drift(t[::-1], readings[::-1])  # in any order: sorted by time
    b, a = np.polyfit(t, y, 1, w=1 / sem)  # numpy's weighted fit: residuals times 1/σ
    assert drift.params["a"] == pytest.approx(a, rel=1e-9) and drift.params["b"] == pytest.approx(b, rel=1e-9)
    np.testing.assert_array_equal(drift.t_s, t)
    assert drift.value(7200.0) == pytest.approx(a + b * 7200.0, rel=1e-9)  # the line extrapolates
    # net change over the span, per hour, relative to the line's mean over the span (a + b·span/2)
    assert drift.drift_percent_per_h == pytest.approx(100 * b * 3600 / (a + b * 1800), rel=1e-9)
    _, err = drift.at(np.array([0.0, 1800.0]))
    assert err[1] < err[0]  # a line is best known in the middle of its data


def test_the_spline_is_held_at_its_end_values_outside_the_span():
    t = np.linspace(100.0, 3700.0, 12)
    readings = 1e-7 * (1 + 0.03 * np.sin(t / 900.0))
    drift = fit_drift(t, readings, model="spline")
    inside = drift.value(np.array([100.0, 3700.0]))
    np.testing.assert_array_equal(drift.value(np.array([0.0, -5e4])), [inside[0]] * 2)
    np.testing.assert_array_equal(drift.value(np.array([3701.0, 1e6])), [inside[1]] * 2)


def test_an_unknown_drift_model_is_named():
    with pytest.raises(ValueError, match="drift model 'cubic': expected one of linear, spline"):
        fit_drift([0.0, 60.0], [1e-7, 1e-7], model="cubic")
