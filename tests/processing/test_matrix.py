"""The N×N BRDF matrix: index convention, channels, binning of samples, symmetry fill."""

import numpy as np
import pytest

from processing.geometry import HemisphereGrid
from processing.matrix import BRDFMatrix, CellState, brdf_matrix, grid_for
from processing.models import CookTorrance, Lambert, ModifiedPhong, Phong

CT = CookTorrance(0.2, 0.7, 0.3, 1.5)


def test_rows_are_light_cells_and_columns_view_cells_in_the_slides_order():
    R = 6
    M = brdf_matrix(CT, R, max_zenith_deg=80.0)
    grid = HemisphereGrid(R, np.radians(80.0))
    assert M.shape == (R * R, R * R) and M.dtype == np.float64
    # k = R·r1 + r2 with r1 the φ index: build the direction from the angles by hand.
    for r1, r2, r3, r4 in [(0, 0, 0, 0), (1, 4, 3, 2), (5, 5, 2, 0), (2, 0, 5, 3)]:
        wi = np.array([np.sin(grid.theta_centers[r2]) * np.cos(grid.phi_centers[r1]),
                       np.sin(grid.theta_centers[r2]) * np.sin(grid.phi_centers[r1]), np.cos(grid.theta_centers[r2])])
        wo = np.array([np.sin(grid.theta_centers[r4]) * np.cos(grid.phi_centers[r3]),
                       np.sin(grid.theta_centers[r4]) * np.sin(grid.phi_centers[r3]), np.cos(grid.theta_centers[r4])])
        assert M[R * r1 + r2, R * r3 + r4] == pytest.approx(float(CT.eval(wi, wo)), rel=1e-12)


def test_matrix_chunking_does_not_change_values(monkeypatch):
    import processing.matrix as pm

    whole = brdf_matrix(CT, 8)
    monkeypatch.setattr(pm, "_PAIRS_PER_CHUNK", 1000)  # 15 rows per block, a ragged last block
    np.testing.assert_array_equal(brdf_matrix(CT, 8), whole)


def test_rgb_models_give_a_channel_first_stack():
    rgb = ModifiedPhong([0.1, 0.2, 0.3], [0.5, 0.4, 0.3], 20.0)
    M = brdf_matrix(rgb, 5)
    assert M.shape == (3, 25, 25)
    for c, (kd, ks) in enumerate([(0.1, 0.5), (0.2, 0.4), (0.3, 0.3)]):
        np.testing.assert_allclose(M[c], brdf_matrix(ModifiedPhong(kd, ks, 20.0), 5), rtol=1e-13)
        assert M[c].flags.c_contiguous


def test_reciprocal_models_give_symmetric_matrices_and_classic_phong_does_not():
    M = brdf_matrix(CT, 8)
    np.testing.assert_allclose(M, M.T, rtol=1e-12)
    P = brdf_matrix(Phong(0.1, 0.5, 10.0), 8)
    assert np.max(np.abs(P - P.T)) > 0.1 * np.max(P)


def test_lambert_matrix_is_constant():
    np.testing.assert_allclose(brdf_matrix(Lambert(0.5), 4), 0.5 / np.pi, rtol=1e-15)


@pytest.mark.parametrize("bad", [0.0, -10.0, 90.5, float("nan")])
def test_max_zenith_outside_0_90_is_rejected(bad):
    with pytest.raises(ValueError, match="max_zenith_deg must be in"):
        brdf_matrix(CT, 4, max_zenith_deg=bad)


def test_model_returning_nan_is_reported():
    def f(wi, wo):
        out = np.ones(np.broadcast_shapes(wi.shape, wo.shape)[:-1])
        out[0, 3] = np.nan
        return out

    with pytest.raises(ValueError, match=r"1 non-finite value.*\(0, 3\)"):
        brdf_matrix(f, 4)


def _centres_deg(R, zmax=90.0):
    g = grid_for(R, zmax)
    return np.degrees(g.phi_centers), np.degrees(g.theta_centers)


def _all_configs(R):
    r1, r2, r3, r4 = (a.ravel() for a in np.meshgrid(*[np.arange(R)] * 4, indexing="ij"))
    return r1, r2, r3, r4


def test_binning_mean_count_and_spread_variance():
    R = 4
    phi, th = _centres_deg(R)
    # Three readings in cell (k, l) = (R·1 + 2, R·3 + 0), one in (0, 0), jittered inside the cells.
    pi = np.array([phi[1] - 10, phi[1], phi[1] + 10, phi[0]])
    ti = np.array([th[2] - 5, th[2], th[2] + 5, th[0]])
    po = np.array([phi[3], phi[3] + 20, phi[3] - 20, phi[0]])
    to = np.array([th[0], th[0] - 5, th[0] + 5, th[0]])
    vals = np.array([1.0, 2.0, 4.0, 7.0])
    m = BRDFMatrix.from_samples(R, pi, ti, po, to, vals)
    k, l = R * 1 + 2, R * 3 + 0
    assert m.values[k, l] == pytest.approx(7.0 / 3)
    assert m.count[k, l] == 3 and m.count[0, 0] == 1
    assert m.variance[k, l] == pytest.approx(np.var(vals[:3], ddof=1) / 3)
    assert np.isnan(m.variance[0, 0])  # one sample, no given variance: unknown
    assert m.state[k, l] == CellState.MEASURED and m.state[0, 0] == CellState.MEASURED
    assert np.count_nonzero(m.state == CellState.MISSING) == R**4 - 2
    assert np.isnan(m.values[1, 1]) and m.count[1, 1] == 0


def test_given_variances_give_the_variance_of_the_mean():
    R = 3
    phi, th = _centres_deg(R)
    one = np.ones(2)
    m = BRDFMatrix.from_samples(R, phi[0] * one, th[1] * one, phi[2] * one, th[2] * one, [1.0, 3.0],
                                variances=[0.5, 1.5])
    k, l = 1, R * 2 + 2
    assert m.values[k, l] == 2.0 and m.variance[k, l] == pytest.approx((0.5 + 1.5) / 4)


def test_angles_wrap_in_phi_and_theta_max_is_the_last_cell():
    R = 4
    m = BRDFMatrix.from_samples(R, [-45.0, 360.0 - 1e-12], [90.0, 0.0], [720.0 + 10, 0.0], [0.0, 89.9], [1.0, 2.0])
    # φ = −45° is the last φ cell (315° … 360°); θ = 90° (the edge) the last θ cell.
    assert m.values[R * 3 + 3, 0] == 1.0
    assert m.values[R * 3 + 0, 3] == 2.0  # 360 − 1e-12 rounds into the last φ cell, not past it


def test_isotropic_and_reciprocal_fill_reproduces_the_model_from_a_quarter_of_the_configurations():
    R = 8
    phi, th = _centres_deg(R)
    r1, r2, r3, r4 = _all_configs(R)
    # A quarter: light azimuth in the first half, light no steeper than the view. Cells with
    # θi > θo need reciprocity, cells with φi in the second half need isotropy.
    take = (r1 < R // 2) & (r2 <= r4)
    assert 0.24 < take.mean() < 0.29
    full = brdf_matrix(CT, R)
    k, l = R * r1 + r2, R * r3 + r4
    m = BRDFMatrix.from_samples(R, phi[r1[take]], th[r2[take]], phi[r3[take]], th[r4[take]], full[k[take], l[take]],
                                isotropic=True, reciprocal=True)
    np.testing.assert_allclose(m.values, full, rtol=1e-10)
    measured = np.zeros((R * R, R * R), bool)
    measured[k[take], l[take]] = True
    np.testing.assert_array_equal(m.state == CellState.MEASURED, measured)
    np.testing.assert_array_equal(m.state == CellState.SYMMETRY, ~measured)
    assert m.fraction(CellState.MISSING) == 0.0 and m.mask.all()
    # Every cell of a class of the grid's 4-fold symmetry pools the measured cells of its class.
    assert m.count[~measured].min() >= 1


def test_each_symmetry_alone_fills_exactly_its_orbits():
    R = 4
    phi, th = _centres_deg(R)
    r1, r2, r3, r4 = _all_configs(R)
    full = brdf_matrix(CT, R)
    k, l = R * r1 + r2, R * r3 + r4
    iso = r1 == 0  # isotropy alone: one light azimuth is enough
    m = BRDFMatrix.from_samples(R, phi[r1[iso]], th[r2[iso]], phi[r3[iso]], th[r4[iso]], full[k[iso], l[iso]],
                                isotropic=True)
    np.testing.assert_allclose(m.values, full, rtol=1e-10)
    assert m.fraction(CellState.SYMMETRY) == pytest.approx(1 - 1 / R)
    up = k <= l  # reciprocity alone: the upper triangle is enough
    m = BRDFMatrix.from_samples(R, phi[r1[up]], th[r2[up]], phi[r3[up]], th[r4[up]], full[k[up], l[up]],
                                reciprocal=True)
    np.testing.assert_allclose(m.values, full, rtol=1e-10)
    np.testing.assert_array_equal(m.state == CellState.SYMMETRY, np.tril(np.ones_like(full, bool), -1))
    # No symmetry declared: the other triangle stays MISSING (NaN).
    m = BRDFMatrix.from_samples(R, phi[r1[up]], th[r2[up]], phi[r3[up]], th[r4[up]], full[k[up], l[up]])
    lower = np.tril(np.ones_like(full, bool), -1)
    assert np.all(m.state[lower] == CellState.MISSING) and np.isnan(m.values[lower]).all()
    # Isotropy does not mix cells of different θ: one measured θ pair leaves the rest MISSING.
    one = (r1 == 0) & (r2 == 1) & (r4 == 2)
    m = BRDFMatrix.from_samples(R, phi[r1[one]], th[r2[one]], phi[r3[one]], th[r4[one]], full[k[one], l[one]],
                                isotropic=True)
    assert m.fraction(CellState.MEASURED) + m.fraction(CellState.SYMMETRY) == pytest.approx(R * R / R**4)


def test_symmetry_fill_pools_equivalent_cells_and_never_overwrites_a_measured_cell():
    R = 6
    phi, th = _centres_deg(R)
    # Two measured cells of one isotropy class (Δφ index r3 − r1 = 1): (0, 1, 1, 3) and (2, 1, 3, 3).
    m = BRDFMatrix.from_samples(R, [phi[0], phi[0], phi[2]], [th[1]] * 3, [phi[1], phi[1], phi[3]], [th[3]] * 3,
                                [1.0, 2.0, 6.0], isotropic=True)
    assert m.values[R * 0 + 1, R * 1 + 3] == 1.5 and m.values[R * 2 + 1, R * 3 + 3] == 6.0
    k, l = R * 4 + 1, R * 5 + 3  # shift s = 4
    assert m.state[k, l] == CellState.SYMMETRY
    assert m.values[k, l] == pytest.approx(3.0) and m.count[k, l] == 3
    assert m.variance[k, l] == pytest.approx(np.var([1.0, 2.0, 6.0], ddof=1) / 3)
    # Δφ = −1 is the mirror image, not a rotation: isotropy alone must not fill it.
    assert m.state[R * 1 + 1, R * 0 + 3] == CellState.MISSING


def test_isotropic_reciprocal_fill_on_data_without_mirror_symmetry():
    # f = T[θi, Δφ, θo] + T[θo, −Δφ, θi] is rotation invariant and reciprocal by construction,
    # but not mirror symmetric (Δφ → −Δφ), unlike every analytic model: a fill that confused
    # the two would pass the model test and fail this one.
    R = 6
    phi, th = _centres_deg(R)
    r1, r2, r3, r4 = _all_configs(R)
    T = np.random.default_rng(0).random((R, R, R))
    d = (r3 - r1) % R
    f = T[r2, d, r4] + T[r4, (-d) % R, r2]
    take = (r1 < R // 2) & (r2 <= r4)
    m = BRDFMatrix.from_samples(R, phi[r1[take]], th[r2[take]], phi[r3[take]], th[r4[take]], f[take],
                                isotropic=True, reciprocal=True)
    full = np.empty((R * R, R * R))
    full[R * r1 + r2, R * r3 + r4] = f
    np.testing.assert_allclose(m.values, full, rtol=1e-14)
    assert np.max(np.abs(T - T[:, (-np.arange(R)) % R, :])) > 0.1  # the data really is not mirror symmetric


@pytest.mark.parametrize("kwargs, match", [
    (dict(theta_i_deg=[95.0]), r"1 sample\(s\) have theta_i_deg outside \[0, 90\]"),
    (dict(theta_o_deg=[-1.0]), "theta_o_deg outside"),
    (dict(values=[np.nan]), "values has 1 non-finite"),
    (dict(phi_o_deg=[0.0, 1.0]), "phi_o_deg has shape"),
    (dict(variances=[-1.0]), "negative variances"),
])
def test_bad_samples_are_rejected_with_what_was_wrong(kwargs, match):
    args = dict(phi_i_deg=[0.0], theta_i_deg=[10.0], phi_o_deg=[0.0], theta_o_deg=[10.0], values=[1.0])
    variances = kwargs.pop("variances", None)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        BRDFMatrix.from_samples(4, **args, variances=variances)


def test_theta_beyond_a_smaller_grid_is_rejected():
    with pytest.raises(ValueError, match=r"outside \[0, 60\]"):
        BRDFMatrix.from_samples(4, [0.0], [61.0], [0.0], [10.0], [1.0], max_zenith_deg=60.0)


def test_from_samples_at_r32_is_vectorized():
    """Counted in Python lines executed, not in seconds: the count is the same on any machine.

    Vectorized, a few hundred lines run (numpy's Python wrappers included); a loop over the
    200 000 samples or the 1M cells would run at least that many. Tracing stops at the limit,
    so a loop fails at once instead of crawling under the tracer.
    """
    import sys

    R = 32
    rng = np.random.default_rng(0)
    n = 200_000
    args = (R, rng.uniform(0, 360, n), rng.uniform(0, 90, n), rng.uniform(0, 360, n), rng.uniform(0, 90, n), rng.random(n))
    limit, lines = 10_000, 0

    class TooManyLines(Exception):
        pass

    def tracer(frame, event, arg):
        nonlocal lines
        if event == "line":
            lines += 1
            if lines > limit:
                raise TooManyLines
        return tracer

    previous = sys.gettrace()
    sys.settrace(tracer)
    try:
        m = BRDFMatrix.from_samples(*args, isotropic=True, reciprocal=True)
    except TooManyLines:
        pytest.fail(f"from_samples ran more than {limit} Python lines for {n} samples: a Python loop over them?")
    finally:
        sys.settrace(previous)
    assert m.values.shape == (R * R, R * R) and m.fraction(CellState.MISSING) == 0.0


def test_a_cell_of_identical_samples_has_exactly_their_value_and_zero_variance():
    """The cell statistics are the corrected two-pass ones (processing.samples): a plain mean of
    values whose sum rounds is a few ulps off, and its spread then is not 0."""
    rng = np.random.default_rng(11)
    n = 4000
    pi, po = rng.uniform(0, 360, n), rng.uniform(0, 360, n)
    ti, to = rng.uniform(0, 80, n), rng.uniform(0, 80, n)
    for c in (0.1, 0.7, 1 / 3, 1e8 + 0.3):  # values whose sums round
        m = BRDFMatrix.from_samples(3, pi, ti, po, to, np.full(n, c), max_zenith_deg=80.0)
        measured = m.state == CellState.MEASURED
        several = measured & (m.count > 1)
        assert several.sum() > 20 and np.all(m.values[measured] == c) and np.all(m.variance[several] == 0.0)
