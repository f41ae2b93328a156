"""acquisition.study.tradeoff_metrics: the validation set, the matrix's bilinear lookup (and the
half-diff one in its own vectors), and the cosine-weighted relative L2 error on it, on a
reference grid and at the cells — exact where they must be, off by a bias where one is put in."""

import numpy as np
import pytest

from acquisition.study.tradeoff_metrics import (
    bilinear_weights,
    cell_error,
    matrix_lookup,
    reconstruction_error,
    truth_at,
    validation_error,
    validation_pairs,
)
from processing import models
from processing.matrix import BRDFMatrix, CellState, brdf_matrix, grid_for


def test_bilinear_weights_are_a_partition_of_unity_and_exact_at_the_centres():
    g = grid_for(5, 80.0)
    P = bilinear_weights(5, 80.0, g.directions())
    np.testing.assert_allclose(P, np.eye(25), atol=1e-12)
    fine = grid_for(17, 80.0).directions()
    P = bilinear_weights(5, 80.0, fine)
    assert np.all(P >= 0) and np.allclose(P.sum(axis=1), 1.0)
    assert np.all((P > 0).sum(axis=1) <= 4)


def _matrix(values, state):
    n = values.shape[0]
    return BRDFMatrix(int(round(n**0.5)), 80.0, values, np.ones((n, n), dtype=np.int64), np.zeros((n, n)), state)


def test_reconstruction_error_is_zero_for_a_constant_brdf_even_with_missing_cells():
    truth = models.Lambert(0.6)
    values = brdf_matrix(truth, 4, max_zenith_deg=80.0)
    state = np.full(values.shape, CellState.MEASURED, dtype=np.uint8)
    state[np.arange(16), np.arange(16)] = CellState.MISSING
    values = np.where(state == CellState.MISSING, np.nan, values)
    err, cov = reconstruction_error(_matrix(values, state), brdf_matrix(truth, 12, max_zenith_deg=80.0), 12)
    assert err < 1e-12  # missing stencil cells are dropped and the rest renormalized
    # only pairs whose two fine directions put all their weight on one and the same diagonal
    # cell have no estimate: R_ref = 3 R puts fine φ and θ index 3k + 1 on coarse centres, and
    # θ below the first or above the last coarse centre is clamped onto it (fine θ 0 and 11)
    from acquisition.study.tradeoff_metrics import _weights
    from processing.geometry import HemisphereGrid

    ref = HemisphereGrid(12, np.radians(80.0))
    phi_k, theta_k = ref.split(np.arange(ref.size))
    on_one = (phi_k % 3 == 1) & ((theta_k % 3 == 1) | (theta_k == 0) | (theta_k == 11))
    coarse = 4 * (phi_k // 3) + np.minimum(theta_k // 3, 3)
    uncovered = on_one[:, None] & on_one[None, :] & (coarse[:, None] == coarse[None, :])
    w = _weights(ref)
    assert uncovered.sum() == 4 * (2**2 + 1 + 1 + 2**2)  # per φ: rings 0 and 3 hold 2 such fine directions, 1 and 2 one
    # exact: weights exactly 0 and 1 at centres (no last-ulp neighbour), the same on every CPU
    assert cov == pytest.approx(1.0 - w[uncovered].sum() / w.sum(), rel=1e-12)
    assert cell_error(_matrix(values, state), brdf_matrix(truth, 4, max_zenith_deg=80.0)) < 1e-12


def test_reconstruction_error_of_a_biased_measurement_and_uncovered_pairs():
    truth = models.Lambert(0.6)
    ref = brdf_matrix(truth, 9, max_zenith_deg=80.0)
    values = brdf_matrix(truth, 3, max_zenith_deg=80.0) * 1.1  # a 10 % calibration error
    state = np.full(values.shape, CellState.MEASURED, dtype=np.uint8)
    assert reconstruction_error(_matrix(values, state), ref, 9) == pytest.approx((0.1, 1.0), rel=1e-9)
    # a light cell nobody measured: fine directions at its own centre (R_ref = 3 R puts one
    # there) have no other stencil cell, so their pairs have no estimate; the rest still err by 10 %
    state[0, :] = CellState.MISSING
    values[0, :] = np.nan
    err, cov = reconstruction_error(_matrix(values, state), ref, 9)
    assert err == pytest.approx(0.1, rel=1e-9) and 0.9 < cov < 1.0


def test_the_validation_set_is_fixed_uniform_in_solid_angle_and_within_the_zenith_limit():
    wi, wo = validation_pairs(80.0, 4000)
    again = validation_pairs(80.0, 4000)
    np.testing.assert_array_equal(wi, again[0])
    np.testing.assert_array_equal(wo, again[1])
    for w in (wi, wo):
        np.testing.assert_allclose(np.linalg.norm(w, axis=1), 1.0)
        assert np.all(w[:, 2] >= np.cos(np.radians(80.0)) - 1e-12)
        # uniform in solid angle: cos θ uniform on [cos 80°, 1], mean in the middle
        assert np.mean(w[:, 2]) == pytest.approx(0.5 * (1 + np.cos(np.radians(80.0))), abs=0.02)
    assert not np.allclose(wi, wo)


def test_validation_error_of_an_exact_and_of_a_constant_wrong_reconstruction():
    truth = models.CookTorrance(0.25, 0.6, 0.25, 1.5, geometry="smith")
    wi, wo = validation_pairs(80.0, 5000)
    f = truth_at(truth, wi, wo)
    assert validation_error(f, f, wi) == (0.0, 1.0)
    err, cov = validation_error(1.1 * f, f, wi)
    assert err == pytest.approx(0.1, rel=1e-12) and cov == 1.0
    est = f.copy()
    est[: len(f) // 2] = np.nan  # pairs without an estimate are left out of the error, not of the coverage
    err, cov = validation_error(est, f, wi)
    assert err == 0.0 and 0.3 < cov < 0.7


def test_matrix_lookup_of_a_lambertian_is_exact_and_a_biased_one_errs_by_its_bias():
    truth = models.Lambert(0.6)
    wi, wo = validation_pairs(80.0, 3000)
    values = brdf_matrix(truth, 4, max_zenith_deg=80.0)
    state = np.full(values.shape, CellState.MEASURED, dtype=np.uint8)
    state[np.arange(16), np.arange(16)] = CellState.MISSING  # dropped and renormalized
    m = _matrix(np.where(state == CellState.MISSING, np.nan, values), state)
    f = truth_at(truth, wi, wo)
    err, cov = validation_error(matrix_lookup(m, wi, wo), f, wi)
    assert err < 1e-12 and cov == 1.0
    err, _ = validation_error(matrix_lookup(_matrix(values * 1.1, np.full_like(state, CellState.MEASURED)), wi, wo),
                              f, wi)
    assert err == pytest.approx(0.1, rel=1e-9)


def test_a_design_on_the_reference_grid_is_exact_there_but_not_on_the_validation_set():
    truth = models.ModifiedPhong(0.3, 0.4, 2.0)
    values = brdf_matrix(truth, 6, max_zenith_deg=80.0)
    values = values.mean(axis=0) if values.ndim == 3 else values
    m = _matrix(values, np.full(values.shape, CellState.MEASURED, dtype=np.uint8))
    ref = brdf_matrix(truth, 6, max_zenith_deg=80.0)
    assert reconstruction_error(m, ref.mean(axis=0) if ref.ndim == 3 else ref, 6)[0] < 1e-12
    wi, wo = validation_pairs(80.0, 5000)
    err, _ = validation_error(matrix_lookup(m, wi, wo), truth_at(truth, wi, wo), wi)
    assert err > 0.01  # the interpolation between the cells is judged too


def test_matrix_lookup_agrees_with_the_dense_bilinear_weights():
    rng = np.random.default_rng(3)
    values = rng.uniform(0.1, 1.0, (25, 25))
    state = np.where(rng.uniform(size=(25, 25)) < 0.2, CellState.MISSING, CellState.MEASURED).astype(np.uint8)
    m = _matrix(np.where(state == CellState.MISSING, np.nan, values), state)
    wi, wo = validation_pairs(80.0, 200)
    Pi, Po = bilinear_weights(5, 80.0, wi), bilinear_weights(5, 80.0, wo)
    V = m.mask.astype(float)
    num = np.einsum("mc,cd,md->m", Pi, np.where(m.mask, values, 0.0), Po)
    den = np.einsum("mc,cd,md->m", Pi, V, Po)
    np.testing.assert_allclose(matrix_lookup(m, wi, wo), num / den, rtol=1e-12)


def test_the_half_diff_lookup_of_a_lambertian_is_exact():
    from acquisition.designs import HalfDiffDesign, half_diff_configurations
    from processing.matrix import BRDFMatrix as M

    pi_, ti, po, to, code = half_diff_configurations(HalfDiffDesign(theta_h_steps=6, theta_d_steps=6, phi_d_steps=6), 80.0)
    ok = code == 0
    m = M.from_samples(6, pi_[ok], ti[ok], po[ok], to[ok], np.full(ok.sum(), 0.2), isotropic=True, reciprocal=True,
                       max_zenith_deg=80.0, parametrization="half-diff")
    wi, wo = validation_pairs(80.0, 3000)
    est = matrix_lookup(m, wi, wo)
    assert np.nanmax(np.abs(est - 0.2)) < 1e-12 and np.isfinite(est).mean() > 0.9
    err, cov = validation_error(est, np.full(len(wi), 0.2), wi)
    assert err < 1e-12 and cov > 0.9
