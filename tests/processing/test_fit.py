"""Fits of ModifiedPhong and CookTorrance: recovery, uncertainties, degenerate data, errors."""

import logging

import numpy as np
import pytest

from processing.fit import fit_cook_torrance, fit_modified_phong
from processing.geometry import mirror, spherical_to_vector
from processing.models import CookTorrance, ModifiedPhong


def grid_pairs(n_theta=8, n_phi=16, max_zenith_deg=85.0):
    """All (ωi, ωo) pairs on a uniform (θ, φ) grid of cell centres — the 'grid' weighting's case."""
    theta = (np.arange(n_theta) + 0.5) * np.radians(max_zenith_deg) / n_theta
    phi = (np.arange(n_phi) + 0.5) * 2 * np.pi / n_phi
    t, p = np.meshgrid(theta, phi, indexing="ij")
    d = spherical_to_vector(t, p).reshape(-1, 3)
    return np.repeat(d, len(d), axis=0), np.tile(d, (len(d), 1))


def near_mirror_pairs(width_rad, seed=0, n_light=20, n_lobe=60, n_broad=30):
    """Light directions with views clustered around their mirror direction (as a gonio scans a
    specular peak) plus broad views: resolves lobes far narrower than any grid."""
    rng = np.random.default_rng(seed)
    wi = spherical_to_vector(np.radians(rng.uniform(5, 70, n_light)), rng.uniform(0, 2 * np.pi, n_light))
    tilt = rng.normal(0.0, 3 * width_rad, (n_light, n_lobe, 2))
    lobe = mirror(wi)[:, None, :] + np.concatenate([tilt, np.zeros((n_light, n_lobe, 1))], axis=-1)
    lobe /= np.linalg.norm(lobe, axis=-1, keepdims=True)
    broad = spherical_to_vector(np.arccos(rng.uniform(0.05, 1, (n_light, n_broad))), rng.uniform(0, 2 * np.pi, (n_light, n_broad)))
    wo = np.concatenate([lobe, broad], axis=1)
    return np.broadcast_to(wi[:, None, :], wo.shape).reshape(-1, 3), wo.reshape(-1, 3)


WI, WO = grid_pairs(n_theta=6, n_phi=12)


def assert_params(result, expected, rtol):
    """The fitted parameters against the truth of noise-free data. The fit stops at trf's
    ftol = xtol = gtol = 1e-12 (processing.fit); a zero-residual problem converges
    quadratically there, so the parameters are then within ~1e-12 relative, plus rounding
    amplified by the conditioning of the stiff lobes. Measured (issue 20): <= 4e-13 relative
    (<= 4e-7 of these bars) on the default and the restricted SIMD and OpenBLAS configurations:
    the bars (1e-7, 1e-6) leave that conditioning room, and nothing a CPU changes comes near."""
    for key, value in expected.items():
        np.testing.assert_allclose(result.params[key], value, rtol=rtol, atol=rtol * 1e-3, err_msg=key)


# ---------------------------------------------------------------- noise-free recovery


def test_modified_phong_rgb_shared_lobe_noise_free():
    truth = dict(kd=[0.1, 0.2, 0.3], ks=[0.5, 0.4, 0.3], exponent=40.0)
    r = fit_modified_phong(WI, WO, ModifiedPhong(**truth).eval(WI, WO))
    assert_params(r, truth, 1e-7)
    assert r.success and not r.singular and r.n_samples == len(WI)
    assert r.free == ("kd[0]", "kd[1]", "kd[2]", "ks[0]", "ks[1]", "ks[2]", "exponent")
    assert r.covariance.shape == (7, 7) and r.residual_rms < 1e-10
    assert isinstance(r.model, ModifiedPhong) and r.model.channels == 3


def test_modified_phong_per_channel_fits_each_lobe():
    truth = dict(kd=[0.1, 0.2, 0.3], ks=[0.5, 0.4, 0.3], exponent=[10.0, 40.0, 160.0])
    f = ModifiedPhong(**truth).eval(WI, WO)
    r = fit_modified_phong(WI, WO, f, channels="per-channel")
    assert_params(r, truth, 1e-7)
    assert r.free[:3] == ("kd[0]", "ks[0]", "exponent[0]") and len(r.free) == 9
    # a shared lobe cannot describe three exponents: its fit is visibly worse
    assert fit_modified_phong(WI, WO, f).residual_rms > 1e3 * max(r.residual_rms, 1e-15)


@pytest.mark.parametrize("geometry", ["v-cavity", "smith"])
def test_cook_torrance_beckmann_noise_free_with_free_ior(geometry):
    truth = dict(kd=[0.05, 0.15, 0.3], ks=[0.7, 0.6, 0.5], roughness=0.2, ior=1.6)
    model = CookTorrance(**truth, geometry=geometry)
    r = fit_cook_torrance(WI, WO, model.eval(WI, WO), geometry=geometry)
    assert_params(r, truth, 1e-6)
    assert r.model.geometry == geometry and not r.singular


def test_cook_torrance_near_mirror_roughness():
    truth = dict(kd=0.05, ks=0.9, roughness=0.01)
    wi, wo = near_mirror_pairs(0.01)
    f = CookTorrance(**truth, ior=1.5, geometry="smith").eval(wi, wo)
    r = fit_cook_torrance(wi, wo, f, weighting="solid-angle", geometry="smith", fixed={"ior": 1.5})
    assert_params(r, truth, 1e-6)
    assert r.uncertainties["ior"] == 0 and "ior" not in r.free


@pytest.mark.parametrize("exponent", [5e3, 5e4])
def test_modified_phong_stiff_lobe(exponent):
    wi, wo = near_mirror_pairs(1 / np.sqrt(exponent), seed=1)
    truth = dict(kd=0.2, ks=0.7, exponent=exponent)
    r = fit_modified_phong(wi, wo, ModifiedPhong(**truth).eval(wi, wo), weighting="solid-angle")
    assert_params(r, truth, 1e-6)


def test_conductor_with_fixed_complex_ior_per_channel():
    ior = np.array([0.27 + 3.6j, 0.68 + 2.6j, 1.2 + 2.3j])
    truth = dict(kd=[0.0, 0.02, 0.04], ks=[1.0, 0.9, 0.8], roughness=0.15)
    f = CookTorrance(**truth, ior=ior, fresnel="conductor", geometry="smith").eval(WI, WO)
    r = fit_cook_torrance(WI, WO, f, fresnel="conductor", geometry="smith", fixed={"ior": ior})
    assert_params(r, truth, 1e-6)
    np.testing.assert_array_equal(r.params["ior"], ior)


def test_fixed_linear_parameter_stays_put():
    f = ModifiedPhong(0.0, 0.6, 25.0).eval(WI, WO)
    r = fit_modified_phong(WI, WO, f, fixed={"kd": 0.0})
    assert r.params["kd"] == 0 and r.uncertainties["kd"] == 0 and r.free == ("ks", "exponent")
    assert_params(r, dict(ks=0.6, exponent=25.0), 1e-7)


def test_parameter_on_its_bound_is_reported_and_exact():
    # a dark offset below zero: the unconstrained kd would be −0.003, the fit puts it on its bound 0
    f = ModifiedPhong(0.0, 0.6, 25.0).eval(WI, WO) - 1e-3
    r = fit_modified_phong(WI, WO, f)
    assert r.params["kd"] == 0.0 and "kd" in r.at_bounds and "ks" not in r.at_bounds
    # pure specular data: kd's optimum is 0, reached to round-off (not trf's asymptotic 1e-7)
    r = fit_modified_phong(WI, WO, ModifiedPhong(0.0, 0.6, 25.0).eval(WI, WO))
    assert 0 <= r.params["kd"] < 1e-8


def test_initial_values_replace_the_grid_search():
    f = ModifiedPhong(0.3, 0.5, 300.0).eval(WI, WO)
    r = fit_modified_phong(WI, WO, f, initial={"exponent": 250.0, "kd": 0.2, "ks": 0.4})
    assert_params(r, dict(kd=0.3, ks=0.5, exponent=300.0), 1e-6)
    # started at the optimum, the optimizer has nothing left to search (the grid start needs more)
    at_truth = fit_modified_phong(WI, WO, f, initial={"exponent": 300.0, "kd": 0.3, "ks": 0.5})
    assert at_truth.nfev < fit_modified_phong(WI, WO, f).nfev


def test_samples_below_the_horizon_are_dropped():
    wi = np.concatenate([WI, [[0.0, 0.6, -0.8]]])
    wo = np.concatenate([WO, [[0.0, 0.0, 1.0]]])
    f = np.concatenate([ModifiedPhong(0.3, 0.5, 30.0).eval(WI, WO), [7.0]])  # junk the model could not fit
    r = fit_modified_phong(wi, wo, f)
    assert r.n_samples == len(WI)
    assert_params(r, dict(kd=0.3, ks=0.5, exponent=30.0), 1e-7)


# ---------------------------------------------------------------- noise and uncertainties

SMALL_WI, SMALL_WO = grid_pairs(n_theta=8, n_phi=12)


def noisy(f, seed, rel=0.01):
    return f * (1 + rel * np.random.default_rng(seed).standard_normal(f.shape))


@pytest.mark.parametrize("fit, model, fixed", [
    (fit_modified_phong, ModifiedPhong(0.2, 0.6, 60.0), None),
    (fit_cook_torrance, CookTorrance(0.2, 0.6, 0.2, 1.5), {"ior": 1.5}),
    (fit_cook_torrance, CookTorrance(0.2, 0.6, 0.2, 1.5, geometry="smith"), {"ior": 1.5}),
])
def test_one_percent_noise_within_stated_uncertainty(fit, model, fixed):
    kwargs = {"geometry": model.geometry} if isinstance(model, CookTorrance) else {}
    f = model.eval(SMALL_WI, SMALL_WO)
    r = fit(SMALL_WI, SMALL_WO, noisy(f, 3), fixed=fixed, **kwargs)
    for key in r.free:
        true = float(model._params[key])
        sigma = float(r.uncertainties[key])
        assert 0 < sigma < 0.05 * true, (key, sigma)
        assert abs(float(r.params[key]) - true) < 4 * sigma, (key, r.params[key], true, sigma)


def test_sandwich_uncertainties_are_calibrated_and_standard_ones_are_not_under_cosine_weights():
    """Over repeated noise draws the z-scores of the default (sandwich) errors spread ~1;
    s²(JᵀJ)⁻¹ under the cosine/grid weights with noise ∝ f is far too small (docstring)."""
    model = CookTorrance(0.2, 0.6, 0.2, 1.5)
    f = model.eval(SMALL_WI, SMALL_WO)
    z = {"sandwich": [], "standard": []}
    for seed in range(12):
        fn = noisy(f, seed)
        for method in z:
            r = fit_cook_torrance(SMALL_WI, SMALL_WO, fn, fixed={"ior": 1.5}, uncertainty=method)
            z[method].append([(r.params[k] - model._params[k]) / r.uncertainties[k] for k in ("kd", "ks", "roughness")])
    spread = {k: np.std(v, axis=0) for k, v in z.items()}
    assert np.all((spread["sandwich"] > 0.5) & (spread["sandwich"] < 1.6)), spread
    assert spread["standard"][2] > 3, spread


def test_chi_square_fit_standard_and_sandwich_agree():
    """weighting='none' with the true sigma: unit-variance residuals, s² ≈ 1, both estimates agree."""
    model = ModifiedPhong([0.2, 0.3], [0.6, 0.5], 60.0)
    f = model.eval(SMALL_WI, SMALL_WO)
    fn, sigma = noisy(f, 5), 0.01 * f
    std = fit_modified_phong(SMALL_WI, SMALL_WO, fn, sigma=sigma, weighting="none", uncertainty="standard")
    sw = fit_modified_phong(SMALL_WI, SMALL_WO, fn, sigma=sigma, weighting="none")
    assert std.residual_rms == pytest.approx(1.0, rel=0.05)
    np.testing.assert_allclose(np.sqrt(np.diag(std.covariance)), np.sqrt(np.diag(sw.covariance)), rtol=0.15)
    np.testing.assert_allclose(std.params["exponent"], 60.0, atol=4 * float(std.uncertainties["exponent"]))


@pytest.mark.parametrize("weighting", ["grid", "solid-angle", "none", "array"])
def test_cost_is_the_documented_metric(weighting):
    """cost = ½ Σ w (f − f_ref)² cos²θi / σ² with the weights of the module notes."""
    f = noisy(ModifiedPhong(0.2, 0.6, 60.0).eval(SMALL_WI, SMALL_WO), 11, rel=0.05)
    sigma = 0.01 + 0.02 * SMALL_WO[:, 2]
    cos_i, sin_i, sin_o = SMALL_WI[:, 2], np.hypot(*SMALL_WI[:, :2].T), np.hypot(*SMALL_WO[:, :2].T)
    user = np.random.default_rng(0).uniform(0.5, 2.0, len(f))
    w = {"grid": sin_i * sin_o * cos_i**2, "solid-angle": cos_i**2, "none": np.ones_like(f), "array": user * cos_i**2}[weighting]
    r = fit_modified_phong(SMALL_WI, SMALL_WO, f, sigma=sigma, weighting=user if weighting == "array" else weighting)
    expected = 0.5 * np.sum(w * (r.model.eval(SMALL_WI, SMALL_WO) - f) ** 2 / sigma**2)
    assert r.cost == pytest.approx(expected, rel=1e-9)
    assert r.residual_rms == pytest.approx(np.sqrt(2 * expected / len(f)), rel=1e-9)


def test_uncertainty_of_log_parametrized_lobe_is_in_natural_units():
    model = ModifiedPhong(0.2, 0.6, 60.0)
    r = fit_modified_phong(SMALL_WI, SMALL_WO, noisy(model.eval(SMALL_WI, SMALL_WO), 9))
    k = r.free.index("exponent")
    assert r.uncertainties["exponent"] == pytest.approx(np.sqrt(r.covariance[k, k]))
    assert 0.01 < r.uncertainties["exponent"] < 3  # in units of the exponent, not of log(1 + n)


# ---------------------------------------------------------------- degenerate data and errors


def test_all_samples_at_one_configuration_is_flagged_singular(caplog):
    wi = np.tile(spherical_to_vector(0.3, 0.1), (50, 1))
    wo = np.tile(spherical_to_vector(0.4, 2.0), (50, 1))
    with caplog.at_level(logging.WARNING, logger="processing.fit"):
        r = fit_modified_phong(wi, wo, ModifiedPhong(0.2, 0.5, 10.0).eval(wi, wo))
    assert r.singular and set(r.undetermined) == {"kd", "ks", "exponent"}
    assert all(np.isinf(r.uncertainties[k]) for k in ("kd", "ks", "exponent"))
    assert all(np.all(np.isfinite(v)) for v in r.params.values()) and np.all(np.isfinite(r.covariance))
    assert "singular" in caplog.text


@pytest.mark.parametrize("fit, extra", [(fit_modified_phong, {}), (fit_cook_torrance, {"fixed": {"ior": 1.5}})])
def test_all_zero_data_gives_zero_reflectance_and_an_undetermined_lobe(fit, extra):
    r = fit(WI, WO, np.zeros((len(WI), 3)), **extra)
    assert r.singular
    lobe = "exponent" if fit is fit_modified_phong else "roughness"
    assert lobe in r.undetermined and np.isinf(r.uncertainties[lobe])
    np.testing.assert_array_equal(r.params["kd"], 0.0)
    np.testing.assert_array_equal(r.params["ks"], 0.0)
    assert all(np.all(np.isfinite(v)) for v in r.params.values())


def test_too_few_samples_is_an_error():
    with pytest.raises(ValueError, match="cannot determine 3 parameters"):
        fit_modified_phong(WI[:3], WO[:3], np.ones(3))


@pytest.mark.parametrize("kwargs, message", [
    (dict(f=np.full(len(WI), np.nan)), "non-finite"),
    (dict(f=np.ones(len(WI) - 1)), "wi must have shape"),
    (dict(sigma=-1.0), "sigma must be finite and > 0"),
    (dict(sigma=np.ones(3)), "does not broadcast"),
    (dict(weighting="cosine"), "weighting must be one of"),
    (dict(weighting=np.ones(4)), "weighting array must have shape"),
    (dict(fixed={"roughness": 0.1}), "unknown parameter 'roughness'"),
    (dict(fixed={"kd": [0.1, 0.2]}), "one value per channel"),
    (dict(channels="rgb"), "channels must be one of"),
    (dict(uncertainty="bootstrap"), "uncertainty must be one of"),
    (dict(fixed={"kd": 0.1, "ks": 0.1, "exponent": 3.0}), "every parameter is fixed"),
])
def test_bad_input_is_named(kwargs, message):
    args = dict(f=np.ones(len(WI)))
    args.update(kwargs)
    f = args.pop("f")
    with pytest.raises(ValueError, match=message):
        fit_modified_phong(WI, WO, f, **args)


def test_directions_that_are_not_unit_vectors_are_rejected():
    with pytest.raises(ValueError, match="not unit length"):
        fit_modified_phong(2 * WI, WO, np.ones(len(WI)))


def test_conductor_needs_a_fixed_ior():
    with pytest.raises(ValueError, match="conductor"):
        fit_cook_torrance(WI, WO, np.ones(len(WI)), fresnel="conductor")
