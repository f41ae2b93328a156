"""Low-rank completion (processing.completion): ALS and HALS called directly against what they
must converge to, and through factorize on partly measured matrices."""

import numpy as np
import pytest

from processing.completion import als, flip_signs, hals
from processing.factorize import factorize
from processing.matrix import brdf_matrix
from processing.models import CookTorrance

from ..numerics import EPS64, assert_within


@pytest.fixture(scope="module")
def ct_matrix():
    return brdf_matrix(CookTorrance(0.2, 0.7, 0.3, 1.5), 16, max_zenith_deg=80.0)


def spectral_start(x, mask, j):
    """The start factorize gives the solvers: the truncated SVD of the zero-filled matrix over the
    measured fraction."""
    p = 1.0 if mask is None else float(mask.mean())
    u, s, vt = np.linalg.svd(np.where(mask, x, 0.0) / p if mask is not None else x, full_matrices=False)
    return u[:, :j], s[:j], vt[:j]


def test_als_on_a_fully_measured_matrix_soft_thresholds_its_singular_values():
    # min ‖X − G Hᵀ‖² + λ(‖G‖² + ‖H‖²) over rank-J factors is reached at the truncated SVD with
    # each σ_j lowered by λ (the balanced factorization's ridge is a nuclear-norm penalty), the
    # singular vectors unchanged. Started from a poor guess (the SVD of half the cells), ALS
    # must end there. The bar, 1e-8, is 100× the worst measured (1e-10 at tol 1e-14) and far
    # below what a wrong ridge would leave (λ/σ_3 ≈ 4e-2 here).
    rng = np.random.default_rng(4)
    n, j = 60, 3
    x = (rng.standard_normal((n, j)) * [100.0, 50.0, 20.0]) @ rng.standard_normal((j, n)) / np.sqrt(n)
    x += 0.01 * rng.standard_normal((n, n))
    lam = 1e-3 * float(np.linalg.norm(x))
    start = spectral_start(x, rng.random((n, n)) < 0.5, j)
    g, h, s, sweeps, converged = als(x, np.ones((n, n), bool), *start, lam, 1e-14, 500, 0)
    U, S, VT = np.linalg.svd(x)
    soft = (U[:, :j] * (S[:j] - lam)) @ VT[:j]
    assert converged and sweeps < 500
    np.testing.assert_allclose(s, S[:j] - lam, rtol=1e-8)
    assert np.linalg.norm(g @ h.T - soft) / np.linalg.norm(soft) < 1e-8
    # the SVD convention: g = u√σ, h = v√σ with orthonormal u, v
    np.testing.assert_allclose(g.T @ g, np.diag(s), atol=1e-12 * s[0])
    np.testing.assert_allclose(h.T @ h, np.diag(s), atol=1e-12 * s[0])


def test_als_stops_at_its_sweep_cap_and_says_it_did_not_converge():
    rng = np.random.default_rng(1)
    x = rng.standard_normal((20, 2)) @ rng.standard_normal((2, 20))
    mask = rng.random(x.shape) < 0.7
    *_, sweeps, converged = als(np.where(mask, x, 0.0), mask, *spectral_start(x, mask, 2), 1e-6, 1e-14, 1, 0)
    assert (sweeps, converged) == (1, False)


def test_a_row_without_a_measured_cell_and_no_ridge_is_refused():
    rng = np.random.default_rng(2)
    x = rng.random((12, 12))
    mask = rng.random(x.shape) < 0.8
    mask[3] = False
    with pytest.raises(ValueError, match=r"singular normal equations in the completion .* raise regularization"):
        als(np.where(mask, x, 0.0), mask, *spectral_start(x, mask, 2), 0.0, 1e-8, 50, 0)


@pytest.mark.parametrize("seed", range(3))
def test_hals_recovers_an_exact_non_negative_rank_two_matrix(seed):
    # Measured: 1.8e-7 to 4.7e-7 after 1000–3300 sweeps at tol 1e-12; a single sweep leaves
    # 7e-2 to 1e-1. The bar, 1e-5, is 20× the worst converged and 7000× below one sweep.
    rng = np.random.default_rng(seed)
    t = rng.random((50, 2)) @ rng.random((2, 40))
    g, h, sigma, sweeps, converged = hals(t, None, *spectral_start(t, None, 2), 0.0, 1e-12, 5000, 0)
    assert converged and (g >= 0).all() and (h >= 0).all()
    assert sigma[0] >= sigma[1] > 0  # the terms in descending weight
    np.testing.assert_allclose(np.linalg.norm(g, axis=0) * np.linalg.norm(h, axis=0), sigma, rtol=1e-12)  # balanced
    assert np.linalg.norm(g @ h.T - t) / np.linalg.norm(t) < 1e-5


def test_flip_signs_makes_each_term_sum_positive_and_keeps_the_product():
    rng = np.random.default_rng(3)
    u = rng.standard_normal((8, 4))
    u[:, 2] = [0.0, 3.0, -5.0, 2.0, 0.0, 0.0, 0.0, 0.0]  # sums to 0: the largest |entry| decides
    u[:, 3] = 0.0  # all zero: left as it is
    vt = rng.standard_normal((4, 6))
    s = np.array([4.0, 3.0, 2.0, 1.0])
    fu, fvt = flip_signs(u, vt)
    assert np.all(fu[:, :2].sum(axis=0) > 0)
    assert fu[2, 2] == 5.0 and np.array_equal(fu[:, 3], u[:, 3])
    np.testing.assert_array_equal(np.abs(fu), np.abs(u))
    # a sign flip is exact: the same products summed, to the rounding of a 4-term sum at most
    assert_within((fu * s) @ fvt, (u * s) @ vt, 4 * EPS64 * (np.abs(u * s) @ np.abs(vt)), "u σ vᵀ")


@pytest.mark.parametrize("fraction", [0.5, 0.1])
def test_masked_completion_recovers_a_low_rank_matrix(fraction):
    rng = np.random.default_rng(11)
    n, r = 256, 3
    truth = rng.standard_normal((n, r)) @ rng.standard_normal((r, n))
    mask = rng.random((n, n)) < fraction
    m = np.where(mask, truth, np.nan)  # unmeasured cells may be NaN
    f = factorize(m, r, mask=mask, method="randomized")
    assert f.method == "als" and f.init_method == "randomized" and f.converged
    assert np.isfinite(f.g).all() and np.isfinite(f.h).all()
    # What is left of an exact rank-r matrix is the ridge's bias, λ = regularization·‖X_Ω‖
    # against σ·p on the measured fraction p: ~regularization/p (1e-6/p at the default); the
    # stopping rule (objective drop < tol = 1e-8 a sweep, the als default) adds ~tol/2 more.
    # Measured 2.6e-6 (p = 0.5) and 1.3e-5 (p = 0.1) on every CPU configuration: the bar is
    # 8× the worst of them.
    assert f.relative_error < 1e-4
    assert np.linalg.norm(f.reconstruct() - truth) / np.linalg.norm(truth) < 1e-4


def test_nonnegative_completion_of_a_nonnegative_low_rank_matrix():
    rng = np.random.default_rng(5)
    truth = rng.random((100, 2)) @ rng.random((2, 100))
    mask = rng.random(truth.shape) < 0.5
    f = factorize(truth, 2, mask=mask, nonnegative=True, tol=1e-9, max_iter=3000)
    assert (f.g >= 0).all() and (f.h >= 0).all()
    assert np.linalg.norm(f.reconstruct() - truth) / np.linalg.norm(truth) < 1e-2


def test_completion_computes_each_mask_pattern_once_with_the_same_result(ct_matrix, monkeypatch):
    """A mask whose rows repeat a few patterns (as an isotropic half-diff matrix's do) gets one
    normal matrix per pattern in the ALS sweeps: the completion is the one computed row by row,
    to rounding; a mask of distinct rows is solved row by row."""
    from processing import completion

    rng = np.random.default_rng(3)
    n = ct_matrix.shape[0]
    patterns = rng.random((4, n)) > 0.3
    patterns[0, ~patterns.any(axis=0)] = True  # every column measured somewhere
    mask = patterns[np.concatenate([np.arange(4), rng.integers(0, 4, n - 4)])]  # each row one of the 4
    assert completion._patterns(mask)[0].shape == (4, n)
    assert completion._patterns(rng.random((n, n)) > 0.3) is None  # nothing repeats: row by row
    fast = factorize(np.where(mask, ct_matrix, 0.0), 4, mask=mask, tol=1e-10, max_iter=400)
    monkeypatch.setattr(completion, "_patterns", lambda m: None)
    plain = factorize(np.where(mask, ct_matrix, 0.0), 4, mask=mask, tol=1e-10, max_iter=400)
    assert fast.iterations == plain.iterations
    np.testing.assert_allclose(fast.reconstruct(), plain.reconstruct(), rtol=1e-9, atol=1e-9 * np.abs(ct_matrix).max())
