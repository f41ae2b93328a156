"""ScatteredBRDF: reconstruction of a BRDF from scattered samples (processing/scattered.py).

Accuracy is measured as acquisition.study.tradeoff does it: the cos²θi-weighted relative L2 error
on 20,000 validation pairs uniform in solid angle (independent of the samples). Samples are
uniform in solid angle up to 80° (the validation pairs too), seeds fixed.
"""

from __future__ import annotations

import numpy as np
import pytest

from acquisition.study.tradeoff import truth_at, validation_error, validation_pairs
from processing.geometry import half_diff_angles, spherical_to_vector, vector_to_spherical
from processing.isotropic import IsotropicTable
from processing.matrix import BRDFMatrix, CellState, brdf_matrix
from processing.models import BRDF, CookTorrance, Phong
from processing.scattered import ScatteredBRDF

ZMAX = 80.0
#: The demo sample.
DEMO = CookTorrance(0.25, 0.6, 0.25, 1.5)
NOISE = 0.01
ISO = dict(isotropic=True, reciprocal=True)
#: k where a test is not about accuracy (no LOO choice of k): local quadratics.
FIXED_K = {True: 25, False: 40}


class TwoLobesRetro(BRDF):
    """Outside the Cook–Torrance family: a sharp (m = 0.08) and a broad (m = 0.4) lobe and
    a retro-reflective lobe ∝ exp(κ (ωi·ωo − 1)) (κ = 20, peak where ωo = ωi)."""

    channels = None
    _params: dict = {}

    def __init__(self):
        self.sharp = CookTorrance(0.15, 0.3, 0.08, 1.5)
        self.broad = CookTorrance(0.0, 0.4, 0.4, 1.5)

    def _eval(self, wi, wo, cos_i, cos_o, above):
        c = np.clip(np.einsum("...i,...i->...", wi, wo), -1.0, 1.0)
        retro = 0.3 * 20.0 / (2 * np.pi) * np.exp(20.0 * (c - 1.0))
        return self.sharp.eval(wi, wo) + self.broad.eval(wi, wo) + retro


def directions(rng, n, zmax=ZMAX):
    """(φ, θ) [deg] of n directions uniform in solid angle up to zmax."""
    c = rng.uniform(np.cos(np.radians(zmax)), 1.0, n)
    return rng.uniform(0.0, 360.0, n), np.degrees(np.arccos(c))


def vec(phi_deg, theta_deg):
    return spherical_to_vector(np.radians(theta_deg), np.radians(phi_deg))


def samples(model, n, seed, noise=0.0):
    """(φi, θi, φo, θo, f): n random pairs, f with relative Gaussian noise ``noise``."""
    rng = np.random.default_rng(seed)
    pi, ti = directions(rng, n)
    po, to = directions(rng, n)
    f = model.eval(vec(pi, ti), vec(po, to))
    if noise:
        f = f * (1.0 + noise * rng.standard_normal(n))
    return pi, ti, po, to, f


@pytest.fixture(scope="module")
def validation():
    return validation_pairs(ZMAX)


def error_of(brdf, model, validation):
    wi, wo = validation
    est = brdf.eval(wi, wo)
    assert np.all(np.isfinite(est)), "dense samples must cover every validation pair"
    return validation_error(est, truth_at(model, wi, wo), wi)[0]


# ------------------------------------------------------------------------------- accuracy

@pytest.fixture(scope="module")
def demo_errors(validation):
    """{(n, prior, noise): validation error} for the demo sample. Without noise the fitted
    prior is the model itself (errors ~1e-9), at any n: one n shows it."""
    out = {}
    for n in (2000, 10000, 50000):
        for noise in (0.0, NOISE):
            data = samples(DEMO, n, seed=n + 1, noise=noise)
            priors = (None, "fit") if noise or n == 2000 else (None,)
            for prior in priors + (("cosines",) if noise and n == 10000 else ()):
                b = ScatteredBRDF.from_samples(*data, prior=prior, max_zenith_deg=ZMAX, **ISO)
                out[n, prior, noise] = error_of(b, DEMO, validation)
    return out


@pytest.mark.parametrize("noise", [0.0, NOISE])
def test_demo_error_decreases_with_samples(demo_errors, noise):
    errs = [demo_errors[n, None, noise] for n in (2000, 10000, 50000)]
    assert errs[0] > errs[1] > errs[2], errs
    # in the family: the fit is exact, what is left is noise averaged over k samples
    fit = [e for (n, prior, z), e in demo_errors.items() if prior == "fit" and z == noise]
    assert max(fit) < (noise if noise else 1e-3), fit


@pytest.mark.parametrize("noise", [0.0, NOISE])
def test_demo_fitted_prior_far_below_no_prior(demo_errors, noise):
    for n in (2000, 10000, 50000) if noise else (2000,):
        none, fit = demo_errors[n, None, noise], demo_errors[n, "fit", noise]
        assert fit < 0.1 * none, (n, none, fit)
    # the product's bar: a glossy sample measured in about an hour (~10^4 samples) within 2 %
    assert demo_errors[10000 if noise else 2000, "fit", noise] < 0.02


def test_demo_cosine_prior_between_none_and_fit(demo_errors):
    errs = {prior: demo_errors[10000, prior, NOISE] for prior in (None, "cosines", "fit")}
    assert errs["fit"] < errs["cosines"] < 0.8 * errs[None], errs


def test_out_of_family_prior_helps(validation):
    model = TwoLobesRetro()
    errs = {}
    for n in (2000, 10000, 50000):
        data = samples(model, n, seed=7 * n, noise=NOISE)
        for prior in (None, "fit") + (("cosines",) if n == 10000 else ()):
            b = ScatteredBRDF.from_samples(*data, prior=prior, max_zenith_deg=ZMAX, **ISO)
            errs[n, prior] = error_of(b, model, validation)
    for n in (2000, 10000, 50000):
        assert errs[n, "fit"] < 0.6 * errs[n, None], errs
    assert errs[2000, "fit"] > errs[10000, "fit"] > errs[50000, "fit"], errs
    # the model-free prior f cos θi cos θo lies between the two
    assert errs[10000, "fit"] < errs[10000, "cosines"] < 0.8 * errs[10000, None], errs


# ------------------------------------------------------------------------------- symmetries

def _pairs(n, seed):
    rng = np.random.default_rng(seed)
    return vec(*directions(rng, n)), vec(*directions(rng, n))


def rel_diff(a, b, same_nan=True):
    """Largest relative difference where both are finite (NaN must match NaN if ``same_nan``)."""
    if same_nan:
        assert np.array_equal(np.isnan(a), np.isnan(b))
    ok = np.isfinite(a) & np.isfinite(b)
    return np.max(np.abs(a[ok] - b[ok]) / np.maximum(np.abs(a[ok]), np.abs(b[ok])).clip(1e-300))


@pytest.mark.parametrize("isotropic", [True, False])
def test_reciprocity_holds_to_rounding_when_declared(isotropic):
    data = samples(DEMO, 3000, seed=11, noise=NOISE)
    b = ScatteredBRDF.from_samples(*data, isotropic=isotropic, reciprocal=True, prior=None,
                                   max_zenith_deg=ZMAX, neighbours=FIXED_K[isotropic])
    wi, wo = _pairs(2000, 12)
    f, g = b.eval(wi, wo), b.eval(wo, wi)
    assert np.all(np.isfinite(f))
    # equivariant by construction: only the rounding of the half/difference angles differs
    assert rel_diff(f, g) < 1e-9
    # also with a prior that is not reciprocal itself (classic Phong): it is symmetrized
    ph = ScatteredBRDF.from_samples(*data, isotropic=isotropic, reciprocal=True, prior=Phong(0.05, 0.3, 20.0),
                                    max_zenith_deg=ZMAX, neighbours=FIXED_K[isotropic])
    assert rel_diff(ph.eval(wi, wo), ph.eval(wo, wi)) < 1e-9
    # without the declaration the two differ at the level of the reconstruction error
    nb = ScatteredBRDF.from_samples(*data, isotropic=isotropic, reciprocal=False, prior=None,
                                   max_zenith_deg=ZMAX, neighbours=FIXED_K[isotropic])
    assert rel_diff(nb.eval(wi, wo), nb.eval(wo, wi), same_nan=False) > 1e-3


def test_isotropy_by_construction():
    data = samples(DEMO, 3000, seed=13)
    b = ScatteredBRDF.from_samples(*data, prior="fit", max_zenith_deg=ZMAX, neighbours=FIXED_K[True], **ISO)
    wi, wo = _pairs(2000, 14)
    ti, pi = vector_to_spherical(wi)
    to, po = vector_to_spherical(wo)
    for turn in (0.3, 2.0, -1.234):
        f = b.eval(spherical_to_vector(ti, pi + turn), spherical_to_vector(to, po + turn))
        assert rel_diff(f, b.eval(wi, wo)) < 1e-9


def test_mirror_only_when_declared():
    data = samples(DEMO, 3000, seed=15, noise=NOISE)
    wi, wo = _pairs(1000, 16)
    flip = np.array([1.0, -1.0, 1.0])
    for isotropic in (True, False):
        m = ScatteredBRDF.from_samples(*data, isotropic=isotropic, reciprocal=True, mirror=True,
                                       max_zenith_deg=ZMAX, neighbours=FIXED_K[isotropic])
        assert rel_diff(m.eval(wi, wo), m.eval(wi * flip, wo * flip)) < 1e-9
    plain = ScatteredBRDF.from_samples(*data, max_zenith_deg=ZMAX, neighbours=FIXED_K[True], **ISO)
    assert rel_diff(plain.eval(wi, wo), plain.eval(wi * flip, wo * flip)) > 1e-3


def test_anisotropic_coordinates_reconstruct_an_isotropic_sample(validation):
    data = samples(DEMO, 20000, seed=17, noise=NOISE)
    b = ScatteredBRDF.from_samples(*data, isotropic=False, reciprocal=True, prior="fit", max_zenith_deg=ZMAX,
                                   neighbours=FIXED_K[False])
    assert error_of(b, DEMO, validation) < 0.02


# ------------------------------------------------------------------------------- degenerate data

def sweeps():
    """Detector sweeps: light at θi ∈ {0, 20, 40, 60}° in φi = 0, detector along θo in the
    planes φo ∈ {0, 45, 90, 180}° — every sample on one of 16 1-D curves."""
    ti, po, to = np.meshgrid([0.0, 20.0, 40.0, 60.0], [0.0, 45.0, 90.0, 180.0], np.linspace(0.0, ZMAX, 400),
                             indexing="ij")
    ti, po, to = ti.ravel(), po.ravel(), to.ravel()
    pi = np.zeros_like(ti)
    return pi, ti, po, to, DEMO.eval(vec(pi, ti), vec(po, to))


@pytest.mark.parametrize("prior", [None, "fit"])
def test_one_dimensional_curves_are_finite_without_warnings(prior, validation):
    # pytest turns warnings into errors (pyproject.toml); numpy's too:
    with np.errstate(divide="raise", invalid="raise", over="raise"):
        b = ScatteredBRDF.from_samples(*sweeps(), prior=prior, max_zenith_deg=ZMAX, **ISO)
        wi, wo = validation
        f = b.eval(wi, wo)
        r = b.loo_residuals()
    cov = b.coverage(wi, wo)
    assert np.array_equal(cov, np.isfinite(f))
    assert cov.mean() > 0.3
    assert np.all(f[cov] >= 0)
    if prior is None:  # ridge-damped slopes: never beyond the neighbours' range widened by half each way
        assert np.max(f[cov]) <= 1.5 * np.max(sweeps()[4])
    else:  # the model is in the family: the fit recovers it from the sweeps
        assert validation_error(f, truth_at(DEMO, wi, wo), wi)[0] < 1e-3
    assert np.all(np.isfinite(r))
    # on the curves themselves the neighbours are dense: the LOO prediction is close
    assert b.error_estimate() < 0.05


def test_groups_make_loo_see_between_paths():
    pi, ti, po, to, f = sweeps()
    path = np.repeat(np.arange(16), 400)  # the sweeps' order: 16 curves of 400 samples
    plain = ScatteredBRDF.from_samples(pi, ti, po, to, f, max_zenith_deg=ZMAX, neighbours=FIXED_K[True], **ISO)
    grouped = ScatteredBRDF.from_samples(pi, ti, po, to, f, max_zenith_deg=ZMAX, neighbours=FIXED_K[True],
                                         groups=path, **ISO)
    # the same reconstruction
    wi, wo = _pairs(500, 50)
    assert np.array_equal(plain.eval(wi, wo), grouped.eval(wi, wo), equal_nan=True)
    r, e = grouped.loo_residuals(), grouped.error_estimate()
    assert r.shape == (6400,) and np.all(np.isfinite(r))
    # along a path the neighbours predict a sample well; from the other paths, far less so
    assert e > 3 * plain.error_estimate()
    one = ScatteredBRDF.from_samples(pi[:400], ti[:400], po[:400], to[:400], f[:400], groups=np.zeros(400),
                                     max_zenith_deg=ZMAX, **ISO)
    assert np.isnan(one.loo_residuals()).all() and np.isnan(one.error_estimate())
    with pytest.raises(ValueError, match="groups has shape"):
        ScatteredBRDF.from_samples(pi, ti, po, to, f, groups=path[:10], **ISO)


def test_near_mirror_lobe():
    model = CookTorrance(0.1, 0.9, 1e-3, 1.5)
    data = samples(model, 3000, seed=19, noise=NOISE)
    wi, wo = _pairs(3000, 20)
    for prior in (None, "fit"):
        b = ScatteredBRDF.from_samples(*data, prior=prior, max_zenith_deg=ZMAX, neighbours=FIXED_K[True], **ISO)
        f = b.eval(wi, wo)
        assert np.all(np.isfinite(f)) and np.all(f >= 0)
        # the specular peak itself
        w = vec(30.0, 40.0)
        peak = b.eval(w, w * np.array([-1.0, -1.0, 1.0]))
        assert np.isfinite(peak) and peak >= 0
        assert np.isfinite(b.error_estimate())


def test_all_zeros():
    pi, ti, po, to, _ = samples(DEMO, 500, seed=21)
    for prior in (None, "fit"):
        b = ScatteredBRDF.from_samples(pi, ti, po, to, np.zeros(500), prior=prior, max_zenith_deg=ZMAX, **ISO)
        wi, wo = _pairs(1000, 22)
        assert np.array_equal(b.eval(wi, wo), np.zeros(1000))
        assert np.array_equal(b.loo_residuals(), np.zeros(500))
        assert b.error_estimate() == 0.0


def test_single_sample():
    b = ScatteredBRDF.from_samples([10.0], [30.0], [200.0], [40.0], [0.7], prior="fit", **ISO)
    assert b.prior is None  # nothing to fit four parameters to
    wi, wo = vec(10.0, 30.0), vec(200.0, 40.0)
    assert b.eval(wi, wo) == pytest.approx(0.7, rel=1e-12)
    assert b.eval(wo, wi) == pytest.approx(0.7, rel=1e-12)  # its reciprocal copy
    far_i, far_o = vec(0.0, 80.0), vec(0.0, 80.0)
    assert np.isnan(b.eval(far_i, far_o)) and not b.coverage(far_i, far_o)
    assert np.isnan(b.loo_residuals()).all() and np.isnan(b.error_estimate())


def test_duplicated_samples():
    data = samples(DEMO, 2000, seed=23)
    twice = [np.concatenate([a, a, a]) for a in data]
    b = ScatteredBRDF.from_samples(*twice, max_zenith_deg=ZMAX, **ISO)
    wi, wo = _pairs(2000, 24)
    assert np.all(np.isfinite(b.eval(wi, wo)))
    # a sample's duplicates are other measurements: they are its nearest neighbours in LOO
    r = b.loo_residuals()
    assert r.shape == (6000,) and np.all(np.isfinite(r))
    assert b.error_estimate() < 0.5 * ScatteredBRDF.from_samples(*data, max_zenith_deg=ZMAX, **ISO).error_estimate()


def test_grazing_directions():
    rng = np.random.default_rng(25)
    n = 3000
    pi, ti = directions(rng, n, 90.0)
    po, to = directions(rng, n, 90.0)
    ti[:300] = 90.0 - 1e-9
    to[300:600] = 90.0 - 1e-9
    f = DEMO.eval(vec(pi, ti), vec(po, to))
    assert np.all(np.isfinite(f))
    b = ScatteredBRDF.from_samples(pi, ti, po, to, f, prior="fit", **ISO)
    q = vec(rng.uniform(0, 360, 1000), np.full(1000, 90.0 - 1e-9))
    g = b.eval(q, vec(*directions(rng, 1000, 90.0)))
    assert np.all(np.isfinite(g)) and np.all(g >= 0)
    assert np.all(np.isfinite(b.loo_residuals()))


@pytest.mark.parametrize("which", ["phi_i_deg", "theta_i_deg", "phi_o_deg", "theta_o_deg", "values"])
def test_non_finite_inputs_refused(which):
    data = dict(zip(["phi_i_deg", "theta_i_deg", "phi_o_deg", "theta_o_deg", "values"], samples(DEMO, 50, seed=27)))
    data[which] = data[which].copy()
    data[which][7] = np.nan
    with pytest.raises(ValueError, match=rf"{which} has 1 non-finite entries, first at sample 7"):
        ScatteredBRDF.from_samples(*data.values(), **ISO)


def test_bad_arguments_refused():
    data = samples(DEMO, 50, seed=29)
    with pytest.raises(ValueError, match="neighbours must be an integer >= 1"):
        ScatteredBRDF.from_samples(*data, neighbours=0, **ISO)
    with pytest.raises(ValueError, match="neighbours must be an integer >= 1"):
        ScatteredBRDF.from_samples(*data, neighbours=-3, **ISO)
    with pytest.raises(ValueError, match="no samples"):
        ScatteredBRDF.from_samples([], [], [], [], [], **ISO)
    with pytest.raises(ValueError, match="theta_[io]_deg outside"):
        ScatteredBRDF.from_samples(*data, max_zenith_deg=30.0, **ISO)
    with pytest.raises(ValueError, match="prior must be None, 'fit', 'cosines' or a BRDF"):
        ScatteredBRDF.from_samples(*data, prior="cook-torrance", **ISO)
    with pytest.raises(ValueError, match="phi_o_deg has shape"):
        ScatteredBRDF.from_samples(data[0], data[1], data[2][:10], data[3], data[4], **ISO)


def test_coverage_nan_is_documented_and_masked():
    rng = np.random.default_rng(31)
    pi, ti = directions(rng, 2000, 20.0)  # light and view near the normal only
    po, to = directions(rng, 2000, 20.0)
    b = ScatteredBRDF.from_samples(pi, ti, po, to, DEMO.eval(vec(pi, ti), vec(po, to)), **ISO)
    wi = np.stack([vec(0.0, 10.0), vec(0.0, 75.0), vec(0.0, 90.0)])
    wo = np.stack([vec(180.0, 10.0), vec(0.0, 75.0), vec(0.0, 100.0)])
    f, cov = b.eval(wi, wo), b.coverage(wi, wo)
    assert np.isfinite(f[0]) and cov[0]  # inside the data
    assert np.isnan(f[1]) and not cov[1]  # θh ≈ 75°: no sample within the coverage radius
    assert f[2] == 0.0 and cov[2]  # below the horizon: 0, the base class's convention
    assert np.isnan(b.eval(np.full(3, np.nan), vec(0.0, 10.0)))
    # beyond max_zenith_deg (above the horizon) nothing either
    c = ScatteredBRDF.from_samples(*samples(DEMO, 2000, seed=32), max_zenith_deg=ZMAX, **ISO)
    assert np.isnan(c.eval(vec(0.0, 85.0), vec(180.0, 10.0)))


# ------------------------------------------------------------------------------- error estimate

@pytest.mark.parametrize("roughness", [0.12, 0.25, 0.5])
def test_loo_estimate_tracks_true_error(roughness, validation):
    model = CookTorrance(0.25, 0.6, roughness, 1.5)
    for n in (2000, 10000):
        b = ScatteredBRDF.from_samples(*samples(model, n, seed=n + 33), prior=None, max_zenith_deg=ZMAX, **ISO)
        true, est = error_of(b, model, validation), b.error_estimate()
        assert 0.5 < est / true < 2.0, (roughness, n, true, est)


def test_loo_tracks_true_error_out_of_family_with_prior(validation):
    model = TwoLobesRetro()
    for n in (2000, 10000):
        b = ScatteredBRDF.from_samples(*samples(model, n, seed=n + 35, noise=NOISE), prior="fit",
                                       max_zenith_deg=ZMAX, **ISO)
        true, est = error_of(b, model, validation), b.error_estimate()
        assert 0.5 < est / true < 2.0, (n, true, est)


def test_loo_residuals_are_located():
    data = samples(DEMO, 5000, seed=37)
    b = ScatteredBRDF.from_samples(*data, prior=None, max_zenith_deg=ZMAX, **ISO)
    r = b.loo_residuals()
    assert r.shape == (5000,) and np.all(np.isfinite(r))
    theta_h = np.degrees(half_diff_angles(vec(data[0], data[1]), vec(data[2], data[3]))[0])
    # the residuals are largest where f changes fastest: at the specular peak
    assert np.sqrt(np.mean(r[theta_h < 10] ** 2)) > 5 * np.sqrt(np.mean(r[theta_h > 40] ** 2))
    # the sample itself is left out: evaluated with it, the reconstruction is far closer
    f_in = b.eval(vec(data[0], data[1]), vec(data[2], data[3]))
    assert np.sqrt(np.mean((f_in - data[4]) ** 2)) < 0.5 * np.sqrt(np.mean(r**2))


# ------------------------------------------------------------------------------- binned forms

@pytest.mark.parametrize("parametrization", ["standard", "half-diff"])
def test_to_matrix(parametrization):
    data = samples(DEMO, 20000, seed=39)
    b = ScatteredBRDF.from_samples(*data, prior="fit", max_zenith_deg=ZMAX, neighbours=FIXED_K[True], **ISO)
    m = b.to_matrix(8, parametrization=parametrization)
    assert isinstance(m, BRDFMatrix) and m.parametrization == parametrization
    truth = brdf_matrix(DEMO, 8, parametrization=parametrization, max_zenith_deg=ZMAX)
    have = m.state == CellState.MEASURED
    assert have.mean() > 0.5
    assert np.all(m.values[m.state == CellState.EMPTY] == 0.0)
    assert np.all(np.isnan(m.values[m.state == CellState.MISSING]))
    assert np.allclose(m.values[have], truth[have], rtol=2e-3, atol=1e-6)


def test_to_isotropic_table():
    data = samples(DEMO, 20000, seed=41)
    b = ScatteredBRDF.from_samples(*data, prior="fit", max_zenith_deg=ZMAX, neighbours=FIXED_K[True], **ISO)
    shape = (16, 16, 32)
    t = b.to_isotropic_table(shape)
    ref = IsotropicTable.from_model(DEMO, shape, max_zenith_deg=ZMAX)
    have = t.state == CellState.MEASURED
    assert have.mean() > 0.4
    assert np.array_equal(t.state == CellState.EMPTY, ref.state == CellState.EMPTY)
    assert np.allclose(t.values[have], ref.values[have], rtol=2e-3, atol=1e-6)
    with pytest.raises(ValueError, match="not declared isotropic"):
        ScatteredBRDF.from_samples(*data, isotropic=False, reciprocal=True).to_isotropic_table(shape)


def test_warp_callable():
    data = samples(DEMO, 3000, seed=43, noise=NOISE)
    wi, wo = _pairs(1000, 44)
    default = ScatteredBRDF.from_samples(*data, neighbours=25, max_zenith_deg=ZMAX, **ISO)
    same = ScatteredBRDF.from_samples(*data, neighbours=25, max_zenith_deg=ZMAX,
                                      warp=lambda th: np.sqrt(th / (np.pi / 2)), **ISO)
    assert rel_diff(default.eval(wi, wo), same.eval(wi, wo)) < 1e-9
    # a lobe-adapted warp: the CDF-like u = 1 − exp(−θh/0.2)
    lobe = ScatteredBRDF.from_samples(*data, neighbours=25, max_zenith_deg=ZMAX,
                                      warp=lambda th: -np.expm1(-th / 0.2), **ISO)
    assert np.all(np.isfinite(lobe.eval(wi, wo)))
    with pytest.raises(ValueError, match="warp must map"):
        ScatteredBRDF.from_samples(*data, warp=lambda th: th * np.nan, **ISO)
    with pytest.raises(ValueError, match="warp must be a callable"):
        ScatteredBRDF.from_samples(*data, warp=2.0, **ISO)
    with pytest.raises(ValueError, match="degree must be 1"):
        ScatteredBRDF.from_samples(*data, degree=3, **ISO)


def test_neighbours_chosen_by_loo():
    # A choice by the smallest LOO score, with the fitted prior's least-squares fit (stopping
    # at ftol = 1e-12) upstream: it must not turn on the last digits. Measured (issue 20): the
    # winner's score is 5.2 % (k = 100 with the prior) and 2.9 % (k = 16 without) below the
    # next candidate's, and the scores agree to 1e-12 across the CPU configurations.
    # in the family with noise, the ratio to the prior is flat: the widest neighbourhood wins
    b = ScatteredBRDF.from_samples(*samples(DEMO, 5000, seed=45, noise=NOISE), prior="fit", max_zenith_deg=ZMAX, **ISO)
    assert b.neighbours == max(b.neighbour_scores) and b.degree == 2
    # without a prior, the lobe is sharp against the sample spacing: a narrow one wins
    c = ScatteredBRDF.from_samples(*samples(DEMO, 2000, seed=46), max_zenith_deg=ZMAX, **ISO)
    assert c.neighbours == min(c.neighbour_scores)
    assert c.neighbour_scores[c.neighbours] == min(c.neighbour_scores.values())


def test_binned_forms_feed_factorization_and_merl(tmp_path):
    from processing.factorize import factorize
    from processing.merl import read_merl, write_merl

    data = samples(DEMO, 20000, seed=47)
    b = ScatteredBRDF.from_samples(*data, prior="fit", max_zenith_deg=ZMAX, neighbours=FIXED_K[True], **ISO)
    m = b.to_matrix(8)
    ref = factorize(brdf_matrix(DEMO, 8, max_zenith_deg=ZMAX), 4)
    fz = factorize(m, 4)
    assert np.all(np.isfinite(fz.g)) and np.all(np.isfinite(fz.h))
    assert np.allclose(fz.singular_values, ref.singular_values, rtol=2e-3)
    shape = (16, 16, 32)
    ours = read_merl(write_merl(tmp_path / "scattered.binary", b.to_isotropic_table(shape)))
    truth = read_merl(write_merl(tmp_path / "model.binary", IsotropicTable.from_model(DEMO, shape, max_zenith_deg=ZMAX)))
    wi, wo = _pairs(2000, 48)
    f, g = ours.eval(wi, wo), truth.eval(wi, wo)
    assert np.array_equal(np.isnan(f), np.isnan(g))
    ok = np.isfinite(g)
    assert ok.mean() > 0.5
    assert np.allclose(f[ok], g[ok], rtol=2e-3, atol=1e-6)


def test_a_near_tie_of_loo_scores_goes_to_the_first_k_tried(monkeypatch):
    # LOO scores agree across CPUs only to ~1e-12: a difference below SAME_SCORE_RTOL must not
    # choose k (the first candidate wins), a real one must
    import processing.scattered as sc

    b = ScatteredBRDF.from_samples(*samples(Phong(0.3, 0.2, 20), 400, 5), prior=None, max_zenith_deg=ZMAX, **ISO,
                                   neighbours=25)
    truth = b._values.copy()
    scale = {}
    monkeypatch.setattr(b, "_loo_predictions", lambda rows: truth[rows] * (1 + scale[b.neighbours]))
    scale.update({25: 0.01 * (1 + 1e-9), 50: 0.01})
    b._choose_neighbours([25, 50])
    assert b.neighbours == 25
    scale.update({25: 0.01 * (1 + 10 * sc.SAME_SCORE_RTOL), 50: 0.01})
    b._choose_neighbours([25, 50])
    assert b.neighbours == 50


def test_isotropic_half_diff_matrix_is_every_cell_evaluated_once_per_theta_h():
    """to_matrix evaluates R³ cell pairs, not R⁴, for an isotropic half-diff matrix: the same
    values (to the rounding of the rotation by φh) and states as evaluating every cell."""
    from processing.geometry import vector_to_spherical
    from processing.models import CookTorrance
    from processing.parametrization import get_parametrization
    from processing.product_error import validation_pairs

    wi, wo = validation_pairs(80.0, 800, seed=5)
    f = CookTorrance(0.3, 0.5, 0.3, 1.5).eval(wi, wo)
    (ti, pi), (to, po) = vector_to_spherical(wi), vector_to_spherical(wo)
    rec = ScatteredBRDF.from_samples(*(np.degrees(a) for a in (pi, ti, po, to)), f, isotropic=True, reciprocal=True,
                                     max_zenith_deg=80.0)
    m = rec.to_matrix(8, parametrization="half-diff")
    cwi, cwo, valid = get_parametrization("half-diff").centres(8, 80.0)
    each = np.where(valid, rec.eval(cwi, cwo), 0.0)  # NaN: valid but not covered (MISSING)
    np.testing.assert_allclose(m.values, each, rtol=1e-12, atol=1e-12 * np.nanmax(np.abs(each)))
    assert np.array_equal(m.state == CellState.EMPTY, ~valid)
    assert np.array_equal(m.state == CellState.MISSING, np.isnan(each)) and np.isnan(each).any()


@pytest.mark.parametrize("reciprocal", [True, False])
def test_isotropic_standard_matrix_is_every_cell_evaluated_once_per_relative_azimuth(reciprocal):
    """to_matrix evaluates R³ cell pairs, not R⁴, for an isotropic standard matrix (row
    (r1, r2), column (r3, r4) is row (0, r2), column ((r3 − r1) mod R, r4)): the same values,
    to the rounding of the rotation by φi, and states as evaluating every cell — but at the
    specular pairs, which take their r1 = 0 row's."""
    from processing.parametrization import get_parametrization
    from processing.product_error import validation_pairs

    wi, wo = validation_pairs(70.0, 300, seed=7)
    f = CookTorrance(0.3, 0.5, 0.3, 1.5).eval(wi, wo)
    (ti, pi), (to, po) = vector_to_spherical(wi), vector_to_spherical(wo)
    rec = ScatteredBRDF.from_samples(*(np.degrees(a) for a in (pi, ti, po, to)), f, isotropic=True,
                                     reciprocal=reciprocal, max_zenith_deg=70.0, coverage_radius=0.08, neighbours=25)
    queries, predict = [], rec._predict
    rec._predict = lambda a, b: (queries.append(len(a)), predict(a, b))[1]  # counts the pairs evaluated
    m = rec.to_matrix(6, max_zenith_deg=80.0)  # beyond the reconstruction's 70°: those cells uncovered too
    del rec._predict
    assert sum(queries) == 6**3
    cwi, cwo, _ = get_parametrization("standard").centres(6, 80.0)
    each = rec.eval(cwi, cwo)  # NaN: not covered (MISSING)
    assert np.isnan(each).any() and np.isfinite(each).any()
    # Specular pairs (θi = θo, Δφ = 180°: θh = 0) have no φd; the rounding of φh decides the
    # ωd each is evaluated at, which a rotation may change. The matrix gives every rotation
    # of one the value of its r1 = 0 row (isotropy); the other cells equal eval to rounding.
    k = np.arange(36)
    r1, r2, r3, r4 = (k // 6)[:, None], (k % 6)[:, None], (k // 6)[None, :], (k % 6)[None, :]
    specular = (r2 == r4) & ((r3 - r1) % 6 == 3)
    other = ~specular
    np.testing.assert_allclose(m.values[other], each[other], rtol=1e-12, atol=1e-12 * np.nanmax(np.abs(each)))
    assert np.array_equal(m.state[other] == CellState.MISSING, np.isnan(each[other]))
    assert np.array_equal(m.state[other] == CellState.MEASURED, np.isfinite(each[other]))
    rows, cols = np.nonzero(specular)
    t = rows % 6
    np.testing.assert_array_equal(m.values[rows, cols], m.values[t, 18 + t])  # row (0, t), column (3, t)
    np.testing.assert_array_equal(m.state[rows, cols], m.state[t, 18 + t])


def test_a_large_evaluation_logs_its_progress(monkeypatch, caplog):
    """Evaluations of at least _PROGRESS_MIN pairs log count, elapsed time and what is left
    (gonio -v shows them), and end with a line that says done."""
    import logging

    import processing.scattered as sc
    from processing.product_error import validation_pairs

    wi, wo = validation_pairs(80.0, 200, seed=3)
    f = CookTorrance(0.3, 0.5, 0.3, 1.5).eval(wi, wo)
    (ti, pi), (to, po) = vector_to_spherical(wi), vector_to_spherical(wo)
    rec = ScatteredBRDF.from_samples(*(np.degrees(a) for a in (pi, ti, po, to)), f, isotropic=True, reciprocal=True,
                                     max_zenith_deg=80.0, neighbours=25)
    qi, qo = validation_pairs(80.0, 3000, seed=4)
    monkeypatch.setattr(sc, "_PROGRESS_MIN", 2000)
    with caplog.at_level(logging.INFO, logger="processing.scattered"):
        rec.eval(qi[:1000], qo[:1000])
        assert not any("local fits" in r.getMessage() for r in caplog.records)  # small: silent
        rec.eval(qi, qo)
    lines = [r.getMessage() for r in caplog.records if "local fits" in r.getMessage()]
    assert lines and lines[-1].startswith("ScatteredBRDF: local fits: 3000 of 3000 pairs") and lines[-1].endswith("(done)")
