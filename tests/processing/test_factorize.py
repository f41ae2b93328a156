"""Factorization into texture pairs: Eckart–Young optimality, completion, constraints, edge cases."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from processing.factorize import _DEFAULT_TOL, LOG_EPSILON_FRACTION, factorize, log_epsilon
from processing.matrix import BRDFMatrix, brdf_matrix, grid_for
from processing.models import CookTorrance

METHODS = ("svd", "randomized", "lanczos")


@pytest.fixture(scope="module")
def ct_matrix():
    return brdf_matrix(CookTorrance(0.2, 0.7, 0.3, 1.5), 16, max_zenith_deg=80.0)


@pytest.fixture(scope="module")
def low_rank_noise():
    rng = np.random.default_rng(7)
    n, r = 200, 6
    scales = np.array([100.0, 50.0, 20.0, 10.0, 5.0, 2.0])
    a = (rng.standard_normal((n, r)) * scales) @ rng.standard_normal((r, n)) / np.sqrt(n)
    return a + 1e-2 * rng.standard_normal((n, n))


def eckart_young(m, j):
    s = np.linalg.svd(m, compute_uv=False)
    return np.sqrt(np.sum(s[j:] ** 2)) / np.linalg.norm(m)


def true_error(m, f):
    return np.linalg.norm(m - f.g @ f.h.T) / np.linalg.norm(m)


@pytest.mark.parametrize("which", ["ct_matrix", "low_rank_noise"])
@pytest.mark.parametrize("j", [1, 3, 8])
def test_svd_meets_eckart_young_and_the_others_come_within_one_percent(request, which, j):
    m = request.getfixturevalue(which)
    optimal = eckart_young(m, j)
    for method in METHODS:
        f = factorize(m, j, method=method)
        assert f.method == method and f.terms == j and f.g.shape == (m.shape[0], j) and f.h.shape == (m.shape[1], j)
        assert f.relative_error == pytest.approx(true_error(m, f), rel=1e-9, abs=1e-14)
        if method == "svd":
            assert abs(f.relative_error - optimal) <= 1e-10
            assert f.spectrum.shape == (min(m.shape),)
        else:  # never below the optimum, but for rounding: both are O(eps·√N) off (absolute, as fractions of ‖M‖)
            # Above it, a bar and not a derived bound: randomized runs a fixed q = 3 passes (no
            # stopping rule), ARPACK converges to machine precision. Measured over the default
            # and the restricted CPU/BLAS configurations (issue 20): randomized ≤ 8.1e-4 above
            # the optimum (ct_matrix J = 3; the rest ≤ 7.1e-4), lanczos ≤ 2e-15, the same on
            # all four to 1e-12 — 12× inside the 1 %.
            assert optimal - 1e-12 <= f.relative_error <= 1.01 * optimal
        assert f.seconds > 0 and np.all(np.diff(f.singular_values) <= 0)


def test_sigma_is_split_evenly_between_g_and_h(low_rank_noise):
    f = factorize(low_rank_noise, 4)
    np.testing.assert_allclose(f.g.T @ f.g, np.diag(f.singular_values), atol=1e-9 * f.singular_values[0])
    np.testing.assert_allclose(f.h.T @ f.h, np.diag(f.singular_values), atol=1e-9 * f.singular_values[0])
    assert np.all(f.g.sum(axis=0) > 0)  # sign convention: Σ u_j > 0


def test_a_symmetric_positive_semidefinite_matrix_gives_g_equal_h():
    rng = np.random.default_rng(3)
    b = rng.random((50, 5))
    f = factorize(b @ b.T, 5)
    np.testing.assert_allclose(f.g, f.h, atol=1e-10)


def test_the_leading_texture_of_a_brdf_is_positive(ct_matrix):
    f = factorize(ct_matrix, 2)
    assert np.all(f.g[:, 0] > 0) and np.all(f.h[:, 0] > 0)  # Perron vector of a positive matrix


def test_randomized_is_reproducible_by_seed(ct_matrix):
    a, b = factorize(ct_matrix, 4, method="randomized"), factorize(ct_matrix, 4, method="randomized")
    np.testing.assert_array_equal(a.g, b.g)
    c = factorize(ct_matrix, 4, method="randomized", seed=1, power_iterations=0)
    assert not np.array_equal(a.g, c.g)


def test_target_error_picks_the_smallest_j(low_rank_noise):
    m = low_rank_noise
    ey = [eckart_young(m, j) for j in range(1, 10)]
    target = 0.5 * (ey[3] + ey[4])  # between J = 4 and J = 5: J = 5 is the smallest that meets it
    f = factorize(m, None, target_error=target)
    assert f.terms == 5 and f.relative_error <= target
    for method in ("randomized", "lanczos"):
        assert factorize(m, None, method=method, target_error=target).terms == 5
    assert factorize(m, None, target_error=10.0).terms == 1
    with pytest.raises(ValueError, match=r"no J <= 3 reaches relative error"):
        factorize(m, 3, target_error=target)  # terms caps the search
    with pytest.raises(ValueError, match="give terms, or terms=None together with target_error"):
        factorize(m, None)


def test_completion_refuses_what_it_cannot_determine():
    m = np.random.default_rng(2).random((40, 40))
    mask = np.eye(40, dtype=bool) | np.roll(np.eye(40, dtype=bool), 1, axis=1)  # two cells per row and column
    mask[5] = False
    with pytest.raises(ValueError, match=r"1 of 40 rows \(light cells ωi\) have no measured cell \(e.g. \[5\]\)"):
        factorize(m, 1, mask=mask)
    mask[5, 5] = True
    with pytest.raises(ValueError, match=r"mask has 79 measured cells, fewer than the 156 unknowns of a rank-2"):
        factorize(m, 2, mask=mask)
    with pytest.raises(ValueError, match=r"no J <= 1 reaches"):
        factorize(m, None, mask=mask, target_error=1e-9)  # the search stops at the largest determined J
    with pytest.raises(ValueError, match="marks no cell as measured"):
        factorize(m, 1, mask=np.zeros((40, 40), bool))


def test_brdf_matrix_object_brings_its_mask():
    R = 6
    g = grid_for(R)
    truth = brdf_matrix(CookTorrance(0.3, 0.5, 0.4, 1.5), R)
    rng = np.random.default_rng(0)
    k, l = np.nonzero(rng.random(truth.shape) < 0.6)
    r1, r2 = np.divmod(k, R)
    r3, r4 = np.divmod(l, R)
    bm = BRDFMatrix.from_samples(R, np.degrees(g.phi_centers[r1]), np.degrees(g.theta_centers[r2]),
                                 np.degrees(g.phi_centers[r3]), np.degrees(g.theta_centers[r4]), truth[k, l])
    f = factorize(bm, 4)
    assert f.method == "als"
    direct = factorize(np.where(bm.mask, bm.values, 0.0), 4, mask=bm.mask)
    # the same zero-filled cells, mask and seed: the same computation, sweep for sweep (1000
    # here, the cap), so identical — not close to within some fraction of a stopping tolerance
    np.testing.assert_array_equal(f.g, direct.g)
    assert f.iterations == direct.iterations


def test_nonnegative_factors(ct_matrix):
    f = factorize(ct_matrix, 4, nonnegative=True)
    assert f.method == "hals" and (f.g >= 0).all() and (f.h >= 0).all()
    # A bar (no Eckart–Young for non-negative factors): HALS ends in a local optimum that
    # depends on its NNDSVD start, and the isotropic matrix's degenerate σ pairs leave that
    # start's basis to the LAPACK kernel. Measured (issue 20): 1.0063, 1.0059 and 1.0050 ×
    # the optimum (88, 119 and 73 sweeps) on the default, the SIMD-restricted and the
    # Prescott-BLAS configurations, the same limits at tol 1e-10; one HALS sweep gives
    # 1.025–1.028. So 1.02 still fails a HALS that did not iterate, and its margin over the
    # converged ones (1.4 %) is 10× their spread (0.13 %).
    assert f.relative_error <= 1.02 * eckart_young(ct_matrix, 4)
    # J = 1: the best rank-1 approximation of a positive matrix is non-negative (Perron).
    one = factorize(ct_matrix, 1, nonnegative=True)
    # Derived from the stopping rule: HALS stops when the objective falls by less than tol
    # (relative) in a sweep; rank-1 alternating least squares converges linearly at a rate
    # ρ ~ (σ2/σ1)⁴ (≈ 0.01 here; any ρ <= 1/2 will do), so the objective is then within
    # tol·ρ/(1 − ρ) <= tol of its limit, and the error (its square root) within tol/2. The
    # ridge moves the limit by (λ/σ1)²/(2 e²) ≈ 8e-13 (what is measured, on every CPU).
    assert one.relative_error == pytest.approx(eckart_young(ct_matrix, 1), rel=_DEFAULT_TOL["hals"])


def test_log_domain_keeps_the_diffuse_floor_of_a_near_mirror_lobe():
    # Roughness 1e-3: spikes ~1e6 times the diffuse floor, at the mirror cells only.
    kd = 0.07
    m = brdf_matrix(CookTorrance(kd, 1.0, 1e-3, 1.5), 16, max_zenith_deg=60.0)
    floor = kd / np.pi
    assert 3e5 < m.max() / floor < 3e6
    low = m < 10 * floor  # everything but the specular spikes
    for j in (1, 2, 4):
        linear, logd = factorize(m, j), factorize(m, j, log_domain=True)
        assert logd.domain == "log" and logd.epsilon == pytest.approx(LOG_EPSILON_FRACTION * floor)
        err = [np.linalg.norm((m - f.reconstruct())[low]) / np.linalg.norm(m[low]) for f in (linear, logd)]
        # Plain SVD spends every term on the spikes and rings through the floor (errors of
        # hundreds of times the floor); the log domain keeps the floor within ~10-30 %.
        assert err[1] < 0.5 and err[1] < 1e-2 * err[0]
        assert logd.relative_error == pytest.approx(true_error_linear(m, logd), rel=1e-9)


def true_error_linear(m, f):
    return np.linalg.norm(m - (np.exp(f.g @ f.h.T) - f.epsilon)) / np.linalg.norm(m)


def test_log_domain_needs_m_plus_epsilon_positive():
    m = np.ones((5, 5))
    m[2, 3] = -1.0
    with pytest.raises(ValueError, match=r"1 measured cell\(s\) are <= −ε"):
        factorize(m, 1, log_domain=True)
    assert factorize(m, 1, log_domain=True, epsilon=2.0).epsilon == 2.0
    with pytest.raises(ValueError, match="cannot be combined"):
        factorize(m, 1, log_domain=True, nonnegative=True)


def test_channel_stacks_are_factorized_per_channel():
    rgb = brdf_matrix(CookTorrance([0.1, 0.2, 0.3], 0.5, 0.3, 1.5), 8)
    out = factorize(rgb, 3)
    assert isinstance(out, tuple) and len(out) == 3
    for c in range(3):
        np.testing.assert_array_equal(out[c].g, factorize(rgb[c], 3).g)


# --- extreme cases ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("kwargs", [dict(method=m) for m in METHODS] + [
    dict(log_domain=True), dict(nonnegative=True), dict(mask=np.eye(8, dtype=bool) | np.eye(8, k=1, dtype=bool)),
    dict(terms=None, target_error=0.1)])
def test_all_zero_matrix_has_zero_error_and_zero_factors(kwargs):
    kwargs = dict(kwargs)
    terms = kwargs.pop("terms", 2)
    f = factorize(np.zeros((8, 8)), terms, **kwargs)
    assert f.relative_error == 0.0 and not f.g.any() and not f.h.any()
    assert np.all(f.reconstruct() == 0.0)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("j", [1, 3])
def test_a_single_nonzero_cell_is_rank_one(method, j):
    m = np.zeros((10, 10))
    m[3, 7] = 5.0
    f = factorize(m, j, method=method)
    assert f.relative_error < 1e-12
    assert f.singular_values[0] == pytest.approx(5.0) and np.all(np.abs(f.singular_values[1:]) < 1e-12)


@pytest.mark.parametrize("method", METHODS)
def test_rank_deficient_matrix_with_more_terms_than_rank(method):
    rng = np.random.default_rng(4)
    m = rng.standard_normal((30, 2)) @ rng.standard_normal((2, 30))
    f = factorize(m, 6, method=method)
    assert f.relative_error < 1e-10
    assert np.all(f.singular_values[2:] < 1e-8 * f.singular_values[0])


def test_nearly_singular_matrix():
    rng = np.random.default_rng(8)
    q1, _ = np.linalg.qr(rng.standard_normal((40, 40)))
    q2, _ = np.linalg.qr(rng.standard_normal((40, 40)))
    s = np.logspace(0, -15, 40)
    m = (q1 * s) @ q2.T
    for j in (1, 5, 39):
        f = factorize(m, j)
        assert abs(f.relative_error - np.sqrt(np.sum(s[j:] ** 2)) / np.linalg.norm(s)) < 1e-10
    assert factorize(m, 5, method="randomized").relative_error <= 1.01 * np.sqrt(np.sum(s[5:] ** 2)) / np.linalg.norm(s)


def test_nan_and_inf_are_reported_unless_masked_out():
    m = np.ones((6, 6))
    m[1, 2], m[4, 0] = np.nan, np.inf
    with pytest.raises(ValueError, match=r"2 non-finite measured cell\(s\) \(1 NaN, 1 inf\), e.g. \(row, column\) \(1, 2\), \(4, 0\)"):
        factorize(m, 1)
    mask = np.isfinite(m)
    f = factorize(m, 1, mask=mask)
    # the ridge's bias, λ/σ1 = regularization (1e-6 at the default) for an all-ones matrix, plus
    # at most tol/2 (5e-9) from the stopping rule: measured 1.04e-6 (error) and 1.35e-6 (worst
    # cell) on every CPU configuration, 7× inside the bars
    assert f.relative_error < 1e-5 and np.allclose(f.reconstruct(), 1.0, rtol=1e-5)
    mask[1, 2] = True
    with pytest.raises(ValueError, match=r"1 non-finite measured cell"):
        factorize(m, 1, mask=mask)


def test_terms_out_of_range():
    m = np.ones((6, 6))
    with pytest.raises(ValueError, match=r"terms=7 exceeds min\(N, N'\) = 6"):
        factorize(m, 7)
    assert factorize(m, 6).terms == 6  # J = N is allowed for svd …
    with pytest.raises(ValueError, match=r"lanczos \(ARPACK\) computes at most .* = 5 terms"):
        factorize(m, 6, method="lanczos")  # … but not for ARPACK
    for bad in (0, -1, 2.0, True):
        with pytest.raises(ValueError, match="terms must be an integer >= 1"):
            factorize(m, bad)
    with pytest.raises(ValueError, match="method must be one of svd, randomized, lanczos"):
        factorize(m, 1, method="qr")


def test_mask_must_be_boolean_and_shaped_like_the_matrix():
    with pytest.raises(ValueError, match="mask must be a boolean array"):
        factorize(np.ones((4, 4)), 1, mask=np.ones((4, 4)))
    with pytest.raises(ValueError, match=r"mask has shape \(3, 4\); expected \(4, 4\)"):
        factorize(np.ones((4, 4)), 1, mask=np.ones((3, 4), bool))


def test_ninety_percent_missing_on_a_brdf_never_returns_nan():
    R = 10
    m = brdf_matrix(CookTorrance(0.3, 0.6, 0.3, 1.5), R, max_zenith_deg=75.0)
    rng = np.random.default_rng(9)
    mask = rng.random(m.shape) < 0.1
    mask[np.arange(R * R), rng.integers(0, R * R, R * R)] = True  # no empty row …
    mask[rng.integers(0, R * R, R * R), np.arange(R * R)] = True  # … or column
    for kwargs in ({}, dict(log_domain=True), dict(nonnegative=True)):
        f = factorize(m, 3, mask=mask, **kwargs)
        assert np.isfinite(f.reconstruct()).all() and np.isfinite(f.relative_error)


def test_log_epsilon_default():
    assert log_epsilon(np.array([[0.0, 2.0], [4.0, 6.0]])) == pytest.approx(LOG_EPSILON_FRACTION * 4.0)
    assert log_epsilon(np.zeros((3, 3))) == 1.0


@given(st.integers(2, 12), st.integers(2, 12), st.integers(1, 12), st.integers(0, 2**32 - 1))
def test_svd_error_is_eckart_young_for_any_matrix(n1, n2, j, seed):
    j = min(j, n1, n2)
    m = np.random.default_rng(seed).standard_normal((n1, n2))
    f = factorize(m, j)
    assert abs(f.relative_error - eckart_young(m, j)) < 1e-10
    assert 0.0 <= f.relative_error <= 1.0
