"""processing/samples.py: the checks every from_samples shares, and the per-bin statistics.

Each caller's own messages are tested with the caller (test_matrix, test_isotropic,
test_scattered); here the shared function itself, on both shapes of values it takes."""

import numpy as np
import pytest

from processing.samples import binned_mean_and_m2, checked_samples, variance_of_mean


def _args(n: int = 5) -> dict:
    return dict(phi_i_deg=np.zeros(n), theta_i_deg=np.full(n, 10.0), phi_o_deg=np.full(n, 180.0),
                theta_o_deg=np.full(n, 20.0), values=np.ones(n))


def test_good_samples_come_back_as_float64_arrays_by_name():
    out = checked_samples("who", **{**_args(3), "values": [1, 2, 3]}, variances=[0, 0, 1], max_zenith_deg=90)
    assert list(out) == ["phi_i_deg", "theta_i_deg", "phi_o_deg", "theta_o_deg", "values", "variances"]
    assert all(a.dtype == np.float64 and a.shape == (3,) for a in out.values())
    assert "variances" not in checked_samples("who", **_args(3), max_zenith_deg=90)


@pytest.mark.parametrize("change, match", [
    (dict(max_zenith_deg=0.0), r"^who: max_zenith_deg must be in \(0, 90\]"),
    (dict(values=np.ones((5, 3))), r"^who: values has shape \(5, 3\); expected \(S,\) — one channel"),
    (dict(theta_o_deg=np.zeros(4)), r"^who: theta_o_deg has shape \(4,\); expected one value per sample, shape \(5,\) "
                                    r"like values \(1-D\)"),
    (dict(variances=np.ones(4)), r"^who: variances has shape \(4,\); expected the shape of values, \(5,\)"),
    (dict(phi_i_deg=[0, 0, np.inf, 0, np.nan]), r"^who: phi_i_deg has 2 non-finite entries, first at sample 2 "),
    (dict(variances=[0, 1, -1, 0, -2]), r"^who: 2 negative variances, first at sample 2 "),
    (dict(theta_i_deg=[10, 10, 10, 70.5, -1]), r"^who: 2 sample\(s\) have theta_i_deg outside \[0, 70\] \(first: "
                                               r"sample 3, .*expected zenith angles within the table$"),
])
def test_each_bad_input_is_one_line_naming_the_array(change, match):
    kwargs = {**_args(), "max_zenith_deg": 70.0, "within": "the table", **change}
    with pytest.raises(ValueError, match=match):
        checked_samples("who", **kwargs)


def test_channels_are_rows_checked_per_sample():
    values = np.ones((5, 3))
    values[3, 1] = np.nan
    with pytest.raises(ValueError, match=r"values has 1 non-finite entries, first at sample 3"):
        checked_samples("who", **{**_args(), "values": values}, max_zenith_deg=90, channels=True)
    with pytest.raises(ValueError, match=r"phi_o_deg has shape \(4,\).*like values' first axis"):
        checked_samples("who", **{**_args(), "values": np.ones((5, 3)), "phi_o_deg": np.zeros(4)},
                        max_zenith_deg=90, channels=True)
    with pytest.raises(ValueError, match=r"values has shape \(5, 0\); expected \(S,\) or \(S, C\)"):
        checked_samples("who", **{**_args(), "values": np.ones((5, 0))}, max_zenith_deg=90, channels=True)
    v = -np.ones((5, 3))
    v[:2] = 0.0
    with pytest.raises(ValueError, match=r"3 negative variances, first at sample 2"):
        checked_samples("who", **{**_args(), "values": np.ones((5, 3))}, variances=v, max_zenith_deg=90,
                        channels=True)


def test_binned_statistics_match_numpy_per_bin():
    rng = np.random.default_rng(2)
    cell = rng.integers(0, 6, 500)
    cell[cell == 4] = 3  # bin 4 empty
    rows = rng.normal(5.0, 2.0, (500, 2))
    count = np.bincount(cell, minlength=6)
    mean, m2 = binned_mean_and_m2(cell, rows, count)
    var = variance_of_mean(count, m2)
    for b in range(6):
        x = rows[cell == b]
        if b == 4:
            assert np.all(np.isnan(mean[b])) and np.all(m2[b] == 0) and np.all(np.isnan(var[b]))
            continue
        # mean of n values: n·eps relative (summation); M2 likewise, a sum of n squares
        tol = x.shape[0] * np.finfo(np.float64).eps
        np.testing.assert_allclose(mean[b], x.mean(axis=0), rtol=tol)
        np.testing.assert_allclose(var[b], x.var(axis=0, ddof=1) / x.shape[0], rtol=4 * tol)


def test_variance_of_mean_from_given_variances_and_its_shapes():
    count = np.array([0, 1, 4])
    vsum = np.array([0.0, 2.0, 8.0])
    np.testing.assert_array_equal(variance_of_mean(count, np.zeros(3), vsum), [np.nan, 2.0, 0.5])
    np.testing.assert_array_equal(variance_of_mean(count, np.array([0.0, 0.0, 6.0])), [np.nan, np.nan, 0.5])
    two = variance_of_mean(count, np.array([[0.0, 0.0], [0.0, 0.0], [6.0, 12.0]]))
    assert two.shape == (3, 2) and np.array_equal(two[2], [0.5, 1.0]) and np.isnan(two[:2]).all()
