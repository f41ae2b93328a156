"""Homomorphic factorization f ≈ p(ωi) q(ωh) p(ωo) (McCool et al. 2001): recovery of a separable
BRDF, Cook–Torrance against the plain SVD, positivity, reciprocity, low-precision storage, edge cases."""

import warnings

import numpy as np
import pytest

from processing.factorize import factorize, log_epsilon
from processing.geometry import HemisphereGrid, spherical_to_vector
from processing.homomorphic import DEFAULT_SMOOTHNESS, HomomorphicFactorization, homomorphic_factorize
from processing.matrix import BRDFMatrix, CellState, brdf_matrix
from processing.models import CookTorrance
from processing.parametrization import get_parametrization

ZENITH = 80.0
CT = CookTorrance(0.25, 0.6, 0.25, 1.5, geometry="smith")

#: Unit roundoff of float16 (round to nearest, 11-bit significand).
F16_U = 2.0**-11


def _neighbour_msd(table: np.ndarray) -> float:
    """Mean squared difference of neighbouring cells of an R×R table [r1 φ, r2 θ]: along θ, along
    φ (periodic) and across the pole — the pairs the fit's smoothness term sums over."""
    R = table.shape[0]
    d = [np.diff(table, axis=1).ravel(), (np.roll(table, -1, axis=0) - table).ravel()]
    if R > 2 and R % 2 == 0:
        d.append(table[: R // 2, 0] - table[R // 2:, 0])
    d = np.concatenate(d)
    return float(np.mean(d * d))


def _truth(rp=8, rq=8, eps=1e-5):
    """A known, exactly separable BRDF: smooth positive tables p, q on the fit's own grids,
    evaluated with the fit's own interpolation (f + ε = p q p exactly)."""
    pg, qg = HemisphereGrid(rp, np.radians(ZENITH)), HemisphereGrid(rq, np.pi / 2, "sqrt")
    phi, th = pg.angles()
    P = 0.4 * np.cos(th) + 0.15 * np.sin(th) * np.cos(phi) - 1.0  # anisotropic: a φ dependence too
    phi, th = qg.angles()
    Q = 1.5 - 2.0 * th**2 + 0.1 * np.sin(th) * np.sin(phi)
    truth = HomomorphicFactorization(np.exp(P).reshape(rp, rp), np.exp(Q).reshape(rq, rq), pg, qg, eps,
                                     0.0, 0.0, 0.0, 0.0, 0)
    return truth, P.reshape(rp, rp), Q.reshape(rq, rq)


def _directions(rng, n, zenith_deg=ZENITH):
    th = np.radians(zenith_deg) * np.sqrt(rng.random(n))
    return spherical_to_vector(th, 2 * np.pi * rng.random(n))


@pytest.mark.parametrize("smoothness", [1e-8, DEFAULT_SMOOTHNESS])
@pytest.mark.parametrize("source", ["standard", "half-diff", "samples"])
def test_an_exactly_separable_brdf_is_recovered(source, smoothness):
    truth, P, Q = _truth()
    eps = truth.epsilon
    if source == "samples":
        rng = np.random.default_rng(3)
        wi, wo = _directions(rng, 3000), _directions(rng, 3000)
        f = truth.eval(wi, wo)
        h = homomorphic_factorize((wi, wo, f), factor_resolution=8, epsilon=eps, smoothness=smoothness,
                                  max_zenith_deg=ZENITH)
        fit_f, fit_hat = f, h.reconstruct()
    else:
        m = brdf_matrix(truth, 8, parametrization=source, max_zenith_deg=ZENITH)
        valid = get_parametrization(source).valid(8, ZENITH)
        h = homomorphic_factorize(m, epsilon=eps, smoothness=smoothness, max_zenith_deg=ZENITH, parametrization=source)
        fit_f, fit_hat = m[valid], h.reconstruct()[valid]
    assert np.all(fit_f > 0) and h.samples == fit_f.size
    # Optimality: mean r² + λ R(x*) <= the objective at the truth = 0 + λ R(truth) (the data fit
    # is exact there up to rounding; the gauge pin costs nothing). So the RMS log residual is
    # at most √(λ R(truth)), R the smoothness term (mean squared neighbour differences of P and Q).
    bound = np.sqrt(smoothness * (_neighbour_msd(P) + _neighbour_msd(Q))) + 1e-9
    assert h.log_residual <= bound, (h.log_residual, bound)
    # Linear domain: |f̂ − f| <= (f + ε)|e^r − 1| <= (f + ε)|r| e^ρ with ρ = max|r| <= √S · RMS.
    S = fit_f.size
    rho = np.sqrt(S) * bound
    lin_bound = np.max(fit_f + eps) * np.exp(rho) * np.sqrt(S) * h.log_residual / np.linalg.norm(fit_f) + 1e-12
    assert h.relative_error <= lin_bound, (h.relative_error, lin_bound)
    assert h.relative_error == pytest.approx(np.linalg.norm(fit_hat - fit_f) / np.linalg.norm(fit_f), rel=1e-12)
    if smoothness <= 1e-8:  # products, not factors (p·c, q/c² fit the same): f̂ is f
        assert h.relative_error < 1e-3, h.relative_error


def test_cook_torrance_beats_the_standard_rank_one_svd():
    m = brdf_matrix(CT, 16, max_zenith_deg=ZENITH)
    svd = factorize(m, 1).relative_error
    mh = brdf_matrix(CT, 16, max_zenith_deg=ZENITH, parametrization="half-diff")
    svd_hd = factorize(mh, 1, empty=~get_parametrization("half-diff").valid(16, ZENITH)).relative_error
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        h = homomorphic_factorize(m, max_zenith_deg=ZENITH)
        refined = homomorphic_factorize(m, max_zenith_deg=ZENITH, refine=10)
    msg = (f"homomorphic (log fit) {h.relative_error:.4f}, refined {refined.relative_error:.4f} "
           f"({refined.iterations} sweeps), standard SVD J=1 {svd:.4f}, half-diff SVD J=1 {svd_hd:.4f}")
    for f in (h, refined):
        assert np.isfinite(f.relative_error) and f.relative_error < svd, msg
        assert np.all(f.p > 0) and np.all(f.q > 0) and np.isfinite(f.p).all() and np.isfinite(f.q).all(), msg
        assert f.p.shape == (16, 16) and f.q.shape == (16, 16) and f.q_grid.spacing == "sqrt"
    # the linear-domain refinement trades log for linear accuracy
    assert refined.relative_error < 0.5 * h.relative_error and refined.log_residual > h.log_residual, msg
    # the same fit from the model itself
    again = homomorphic_factorize(CT, 16, max_zenith_deg=ZENITH)
    np.testing.assert_array_equal(again.p, h.p)
    np.testing.assert_array_equal(again.q, h.q)


@pytest.fixture(scope="module")
def ct_fit():
    return homomorphic_factorize(brdf_matrix(CT, 16, max_zenith_deg=ZENITH), max_zenith_deg=ZENITH, refine=3)


def test_reciprocity_is_exact(ct_fit):
    rng = np.random.default_rng(5)
    wi, wo = _directions(rng, 4000, 90.0), _directions(rng, 4000, 90.0)
    for interpolation in ("log", "linear"):
        a, b = ct_fit.eval(wi, wo, interpolation), ct_fit.eval(wo, wi, interpolation)
        inside = np.isfinite(a)
        assert inside.sum() > 2000  # the rest: beyond p's 80° grid (NaN both ways)
        np.testing.assert_array_equal(a, b)
        assert np.all(a[inside] >= 0)


def test_eval_conventions(ct_fit):
    n = np.array([0.0, 0.0, 1.0])
    grazing = spherical_to_vector(np.radians(ZENITH), 0.3)
    horizon = np.array([1.0, 0.0, 0.0])
    below = spherical_to_vector(np.radians(120.0), 1.0)
    beyond = spherical_to_vector(np.radians(85.0), 1.0)  # above the horizon, beyond p's grid: never fitted
    wi = np.stack([n, grazing, horizon, below, [np.nan] * 3, beyond])
    f = ct_fit.eval(wi, n)
    assert np.isfinite(f[:2]).all() and np.all(f[:2] > 0)
    assert f[2] == 0 and f[3] == 0 and np.isnan(f[4]) and np.isnan(f[5])
    assert ct_fit.eval(wi[:, None, :], wi[None, :, :]).shape == (6, 6)
    built, _, _ = _truth()  # made directly: it evaluates, but has no fitted points
    assert np.isnan(built.quantized("float16").relative_error)
    with pytest.raises(ValueError, match="no fitted points"):
        built.reconstruct()
    with pytest.raises(ValueError, match="unit length"):
        ct_fit.eval(2 * n, n)
    with pytest.raises(ValueError, match="interpolation"):
        ct_fit.eval(n, n, "cubic")
    # blending p and q linearly (a texture unit) is never below blending their logs: the weighted
    # arithmetic mean bounds the geometric one (AM–GM), and max(· − ε, 0) is monotone
    rec_log, rec_lin = ct_fit.reconstruct("log"), ct_fit.reconstruct("linear")
    assert np.all(rec_lin >= rec_log * (1 - 1e-12) - 1e-15)


@pytest.mark.parametrize("storage", ["float16", "uint8"])
def test_low_precision_storage_changes_the_error_by_less_than_its_rounding(ct_fit, storage):
    f = brdf_matrix(CT, 16, max_zenith_deg=ZENITH)
    q = ct_fit.quantized(storage)
    assert q.storage == storage and q.codes["p"].dtype == np.dtype(storage)
    assert np.all(q.p > 0) and np.all(q.q > 0)
    if storage == "float16":
        fi = np.finfo(np.float16)
        assert fi.tiny < ct_fit.p.min() and ct_fit.p.max() < fi.max and fi.tiny < ct_fit.q.min() and ct_fit.q.max() < fi.max
        np.testing.assert_array_equal(q.p, ct_fit.p.astype(np.float16).astype(float))
        per_point = (1 + F16_U) ** 3 - 1  # p twice, q once; log interpolation keeps each within (1 + u)
    else:
        per_point = np.expm1(q.codes["p_step"] + 0.5 * q.codes["q_step"])  # half a step on each of P, P, Q
    # |f̂' − f̂| <= per_point · (f̂ + ε) pointwise (the clamp at 0 is 1-Lipschitz), so the error moves
    # by at most per_point · ‖f̂ + ε‖ / ‖f‖ (plus the rounding of the log/exp, ~1e-15 relative)
    fh = ct_fit.reconstruct()
    bound = per_point * (1 + 1e-12) * np.linalg.norm(fh + ct_fit.epsilon) / np.linalg.norm(f) + 1e-13
    change = abs(q.relative_error - ct_fit.relative_error)
    assert change <= bound, (storage, change, bound, ct_fit.relative_error, q.relative_error)
    assert np.isfinite(q.relative_error)
    if storage == "float16":
        assert bound < 2e-3
    with pytest.raises(ValueError, match="storage"):
        ct_fit.quantized("int4")


def test_a_near_mirror_lobe_and_grazing_directions_stay_finite():
    mirror = CookTorrance(0.25, 0.6, 1e-3, 1.5, geometry="smith")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = brdf_matrix(mirror, 16, max_zenith_deg=ZENITH)
        svd = factorize(m, 1).relative_error
        h = homomorphic_factorize(m, max_zenith_deg=ZENITH)
        r = homomorphic_factorize(m, max_zenith_deg=ZENITH, refine=10)
        msg = f"mirror lobe (peak {m.max():.3g}/sr): log fit {h.relative_error:.4f}, refined {r.relative_error:.4f}, SVD J=1 {svd:.4f}"
        for f in (h, r):
            assert np.isfinite(f.relative_error) and np.all(f.p > 0) and np.all(f.q > 0), msg
            assert np.isfinite(f.p).all() and np.isfinite(f.q).all() and np.isfinite(f.reconstruct()).all(), msg
        assert h.relative_error < svd and r.relative_error < 0.5 * svd, msg
        # grazing: the full hemisphere, and scattered samples within 1e-6 rad of the horizon
        g = homomorphic_factorize(CT, 16, refine=3)
        assert np.isfinite(g.relative_error) and g.relative_error < 1, g.relative_error
        rng = np.random.default_rng(9)
        th = np.pi / 2 - 1e-6 * rng.random(500)
        wi, wo = spherical_to_vector(th, 2 * np.pi * rng.random(500)), _directions(rng, 500, 90.0)
        s = homomorphic_factorize((wi, wo, CT.eval(wi, wo)), factor_resolution=8)
        assert np.isfinite(s.relative_error) and np.isfinite(s.eval(wi, wo)).all(), s.relative_error
        assert np.isfinite(g.eval(wi, wo)).all()


def _masked(m, keep, R=16):
    state = np.where(keep, CellState.MEASURED, CellState.MISSING).astype(np.uint8)
    return BRDFMatrix(R, ZENITH, np.where(keep, m, np.nan), keep.astype(np.int64), np.full(m.shape, np.nan), state)


def test_ninety_percent_missing():
    m = brdf_matrix(CT, 16, max_zenith_deg=ZENITH)
    keep = np.random.default_rng(1).random(m.shape) < 0.1
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        full = homomorphic_factorize(m, max_zenith_deg=ZENITH, refine=10)
        h = homomorphic_factorize(_masked(m, keep), refine=10)
    rec = h.reconstruct()  # every cell, the missing ones predicted
    completion = np.linalg.norm(rec - m) / np.linalg.norm(m)
    msg = f"10% of cells: fit {h.relative_error:.4f} on them, {completion:.4f} on all cells; all cells fitted {full.relative_error:.4f}"
    assert h.samples == keep.sum() and np.isfinite(rec).all(), msg
    assert h.relative_error == pytest.approx(np.linalg.norm((rec - m)[keep]) / np.linalg.norm(m[keep]), rel=1e-12)
    assert np.all(h.p > 0) and np.all(h.q > 0)
    assert completion < 3 * full.relative_error and completion < 1, msg


def test_a_single_cell_is_fitted_exactly_and_all_zeros_give_the_epsilon_floor():
    m = brdf_matrix(CT, 16, max_zenith_deg=ZENITH)
    keep = np.zeros(m.shape, bool)
    keep[17, 40] = True
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        one = homomorphic_factorize(_masked(m, keep))
        # one equation: constant P and Q fit it with no smoothness cost, so the fit is exact
        assert one.samples == 1 and one.relative_error < 1e-12, one.relative_error
        assert np.isfinite(one.reconstruct()).all() and np.all(one.p > 0)
        zero = homomorphic_factorize(np.zeros((64, 64)), refine=3)
    # documented: ε = 1 (log_epsilon of no positive value), log(0 + 1) = 0, p = q = 1, f̂ = 0
    assert zero.epsilon == log_epsilon(np.zeros(3)) == 1.0
    np.testing.assert_array_equal(zero.p, np.ones((8, 8)))
    np.testing.assert_array_equal(zero.q, np.ones((8, 8)))
    assert zero.relative_error == 0.0 and zero.log_residual == 0.0
    np.testing.assert_array_equal(zero.reconstruct(), np.zeros((64, 64)))
    assert zero.quantized("uint8").relative_error == 0.0


def test_exact_zeros_off_the_lobe():
    spec = CookTorrance(0.0, 0.6, 0.25, 1.5, geometry="smith")  # kd = 0: f = 0 where G or F vanishes
    m = brdf_matrix(spec, 8, max_zenith_deg=90.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        h = homomorphic_factorize(m, refine=5)
    assert np.isfinite(h.relative_error) and h.relative_error < 1 and np.all(h.reconstruct() >= 0)
    assert h.epsilon == pytest.approx(log_epsilon(m))


def test_channels_and_weights():
    rgb = CookTorrance([0.1, 0.25, 0.4], 0.6, 0.25, 1.5, geometry="smith")
    fits = homomorphic_factorize(rgb, 8, max_zenith_deg=ZENITH)
    assert len(fits) == 3 and all(np.isfinite(f.relative_error) for f in fits)
    single = homomorphic_factorize(CookTorrance(0.25, 0.6, 0.25, 1.5, geometry="smith"), 8, max_zenith_deg=ZENITH)
    np.testing.assert_allclose(fits[1].p * fits[1].q.max(), single.p * single.q.max(), rtol=1e-9)
    w = homomorphic_factorize(CT, 8, max_zenith_deg=ZENITH, weights="solid_angle")
    assert np.isfinite(w.relative_error) and np.all(w.p > 0)


@pytest.mark.parametrize("kwargs, match", [
    (dict(smoothness=-1.0), "smoothness"),
    (dict(smoothness=float("nan")), "smoothness"),
    (dict(epsilon=0.0), "epsilon"),
    (dict(factor_resolution=0), "factor_resolution"),
    (dict(factor_resolution=(8, 8, 8)), "factor_resolution"),
    (dict(refine=-1), "refine"),
    (dict(weights="uniform"), "weights"),
    (dict(weights=np.ones(3)), "weights"),
    (dict(max_zenith_deg=95.0), "max_zenith_deg"),
    (dict(resolution=5), "R²"),
    (dict(smoothness=0.0, factor_resolution=(4, 32)), "singular"),
])
def test_bad_arguments_raise_one_line_errors(kwargs, match):
    m = brdf_matrix(CT, 4, max_zenith_deg=ZENITH)
    kwargs = dict(kwargs)
    resolution = kwargs.pop("resolution", None)
    with pytest.raises(ValueError, match=match) as e:
        homomorphic_factorize(m, resolution, **kwargs)
    assert "\n" not in str(e.value)


def test_bad_data_raise_one_line_errors():
    m = brdf_matrix(CT, 4, max_zenith_deg=ZENITH)
    for bad in (np.nan, np.inf):
        mm = m.copy()
        mm[2, 3] = bad
        with pytest.raises(ValueError, match="non-finite"):
            homomorphic_factorize(mm)
    mm = m.copy()
    mm[0, 0] = -1.0
    with pytest.raises(ValueError, match="epsilon"):
        homomorphic_factorize(mm)
    with pytest.raises(ValueError, match="no cell"):
        homomorphic_factorize(_masked(m, np.zeros(m.shape, bool), R=4))
    with pytest.raises(ValueError, match="resolution"):
        homomorphic_factorize(CT)
    n = np.array([[0.0, 0.0, 1.0]])
    with pytest.raises(ValueError, match="horizon"):
        homomorphic_factorize((n, -n, np.ones(1)))
    with pytest.raises(ValueError, match="shape"):
        homomorphic_factorize((n, n, np.ones(2)))
    # MISSING cells may hold NaN: they are never read
    keep = np.ones(m.shape, bool)
    keep[1, 1] = False
    assert np.isfinite(homomorphic_factorize(_masked(m, keep, R=4)).relative_error)


@pytest.mark.parametrize("c", [1e-200, 1e200])
def test_the_fit_is_scale_equivariant_and_nothing_overflows(c):
    m = brdf_matrix(CT, 8, max_zenith_deg=ZENITH)
    base = homomorphic_factorize(m, max_zenith_deg=ZENITH, refine=5)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        h = homomorphic_factorize(c * m, max_zenith_deg=ZENITH, refine=5)
        rec = h.reconstruct()
    assert h.epsilon == pytest.approx(c * base.epsilon, rel=1e-15)
    # The fit runs on (f + ε)/max(f + ε) either way: the same up to the rounding of that
    # division, provided both runs take the same Gauss–Newton sweeps. They do: refine = 5 ends
    # at the cap, far from the stall test (a relative objective drop below 1e-10): the error
    # still moves by 3e-4 of itself between 5 and 10 sweeps here, so no stopping decision can
    # differ between them (one sweep more or less would move the reconstruction by far more
    # than rounding).
    assert h.iterations == base.iterations == 5
    # then rounding only (~1e-16) through 5 normal-equation solves of κ ≲ 1e8 (see
    # test_eliminating_the_q_block_solves_the_same_equations): measured 1e-14 (error) and
    # 1.3e-13 (reconstruction) relative, on every CPU configuration (issue 20)
    assert h.relative_error == pytest.approx(base.relative_error, rel=1e-9), (h.relative_error, base.relative_error)
    np.testing.assert_allclose(rec / c, base.reconstruct(), rtol=1e-8, atol=1e-12 * m.max())
    assert np.isfinite(h.p).all() and np.isfinite(h.q).all() and np.all(h.p > 0) and np.all(h.q > 0)


def test_eliminating_the_q_block_solves_the_same_equations(monkeypatch):
    import processing.homomorphic as hm

    m = brdf_matrix(CT, 8, max_zenith_deg=ZENITH)
    kwargs = dict(max_zenith_deg=ZENITH, factor_resolution=(8, 32), refine=2)
    assert 32 * 32 >= hm._SCHUR_MIN
    schur = homomorphic_factorize(m, **kwargs)
    monkeypatch.setattr(hm, "_SCHUR_MIN", 10**9)
    direct = homomorphic_factorize(m, **kwargs)
    # both end at the refine cap (2 sweeps; a third still takes the error from 0.197 to 0.192,
    # far from the stall test): the same sweeps, so only the solver's rounding differs
    assert schur.iterations == direct.iterations == 2
    # the same positive definite system, two factorizations: agreement to its conditioning
    # (smoothness 1e-4 against data weights ~1/S: κ ≲ 1e8, so ~1e-8 relative on the solution;
    # measured 2.3e-12 on the reconstruction, 2.4e-14 on the error, on every CPU configuration)
    np.testing.assert_allclose(schur.reconstruct(), direct.reconstruct(), rtol=1e-6, atol=1e-9 * m.max())
    assert schur.relative_error == pytest.approx(direct.relative_error, rel=1e-6)
