"""processing.product_error: a product's held-out error on the validation set, against the truth."""

import numpy as np
import pytest

from processing.geometry import vector_to_spherical
from processing.models import CookTorrance
from processing.product_error import MIN_COVERAGE, ProductJudge, validation_pairs, weighted_relative_error
from processing.scattered import ScatteredBRDF

TRUTH = CookTorrance(0.3, 0.5, 0.3, 1.5, geometry="smith")
ZMAX = 80.0


def _samples(n, rng, noise=0.0):
    wi, wo = validation_pairs(ZMAX, n, seed=int(rng.integers(1 << 30)))
    f = TRUTH.eval(wi, wo)
    sigma = noise * f
    f = f + rng.normal(0.0, 1.0, n) * sigma
    (ti, pi), (to, po) = vector_to_spherical(wi), vector_to_spherical(wo)
    return [np.degrees(a) for a in (pi, ti, po, to)], f, sigma


def _reference(n=3000, noise=0.0, seed=1, groups=None):
    rng = np.random.default_rng(seed)
    (pi, ti, po, to), f, sigma = _samples(n, rng, noise)
    rec = ScatteredBRDF.from_samples(pi, ti, po, to, f, isotropic=True, reciprocal=True, max_zenith_deg=ZMAX,
                                     prior="fit")
    return rec, f, sigma


def _judge(rec, sigma, groups=None, **kw):
    r = rec.held_out_residuals(groups if groups is not None else np.arange(rec.n_samples) % 5)
    return ProductJudge(rec, r, sigma, max_zenith_deg=ZMAX, truth=TRUTH, **kw)


@pytest.fixture(scope="module")
def clean():
    rec, f, sigma = _reference()
    return rec, _judge(rec, sigma)


def test_the_reconstruction_judged_by_its_held_out_residuals_is_near_its_true_error(clean):
    rec, judge = clean
    e = judge.judge("reconstruction", judge.at(rec))
    assert e.against_reconstruction == 0.0 and e.truth is not None and e.held_out is not None
    # 5-fold on 3,000 samples: the held-out prediction sees 4/5 of the data, so it errs a
    # little more than the full reconstruction; the bar is the factor 1.5
    assert e.truth / 1.5 <= e.held_out <= 1.5 * e.truth, e


def test_a_product_off_by_ten_percent_is_stated_so(clean):
    rec, judge = clean
    e = judge.judge("scaled", 1.1 * judge.at(TRUTH))
    assert e.truth == pytest.approx(0.1, rel=1e-12)  # exactly 10 % everywhere, by construction
    assert 0.1 / 1.5 <= e.held_out <= 0.1 * 1.5
    assert e.against_reconstruction == pytest.approx(0.1, abs=2 * judge.judge("r", judge.at(rec)).truth)


def test_the_noise_of_the_samples_is_not_counted_as_product_error():
    rec, f, sigma = _reference(noise=0.05, seed=2)
    judge = _judge(rec, sigma)
    e = judge.judge("reconstruction", judge.at(rec))
    naive = _judge(rec, np.zeros_like(sigma)).judge("reconstruction", judge.at(rec))
    assert naive.held_out > e.held_out  # σ² subtracted
    assert e.truth / 1.5 <= e.held_out <= 1.5 * e.truth, (e, naive)


def test_a_floor_from_the_truth_tabulated_and_unknown_without_it(clean):
    rec, judge = clean
    e = judge.judge("p", judge.at(rec), floor_values=judge.at(TRUTH))
    assert (e.floor, e.floor_source) == (0.0, "truth tabulated")
    real = ProductJudge(rec, rec.held_out_residuals(np.arange(rec.n_samples) % 5), np.zeros(rec.n_samples),
                        max_zenith_deg=ZMAX)
    e = real.judge("p", 1.05 * real.at(rec))
    assert e.truth is None and e.floor_source == "reconstruction re-tabulated"
    assert e.floor == pytest.approx(0.05, rel=1e-9)


def test_the_data_cannot_tell_without_held_out_residuals_or_coverage(clean):
    rec, _ = clean
    one_group = ProductJudge(rec, rec.held_out_residuals(np.zeros(rec.n_samples)), np.zeros(rec.n_samples),
                             max_zenith_deg=ZMAX)
    e = one_group.judge("p", one_group.at(rec))
    assert e.held_out is None and "single group" in e.note and "unknown" in e.describe()
    # samples in a corner only: most validation pairs are beyond the coverage radius
    rng = np.random.default_rng(3)
    (pi, ti, po, to), f, _ = _samples(4000, rng)
    keep = (ti < 20) & (to < 20)
    corner = ScatteredBRDF.from_samples(pi[keep], ti[keep], po[keep], to[keep], f[keep], isotropic=True,
                                        reciprocal=True, max_zenith_deg=ZMAX)
    j = ProductJudge(corner, corner.held_out_residuals(np.arange(corner.n_samples) % 5), np.zeros(corner.n_samples),
                     max_zenith_deg=ZMAX)
    assert j.coverage < MIN_COVERAGE
    e = j.judge("p", j.at(corner))
    assert e.held_out is None and "cannot tell" in e.note


def test_nan_never_leaks_and_a_missing_product_value_reads_as_zero(clean):
    rec, judge = clean
    p = judge.at(TRUTH).copy()
    p[::2] = np.nan
    e = judge.judge("half missing", p)
    assert all(np.isfinite(x) for x in (e.held_out, e.against_reconstruction, e.truth))
    assert e.truth == pytest.approx(weighted_relative_error(np.where(np.isnan(p), 0.0, p), judge.truth_at,
                                                            judge.weights)[0], rel=1e-12)


def test_held_out_residuals_leave_whole_groups_out():
    rec, f, _ = _reference(n=600, seed=4)
    loo = rec.loo_residuals()
    same = rec.held_out_residuals(np.arange(rec.n_samples))
    np.testing.assert_array_equal(loo, same)  # one sample per group: leave-one-out itself
    halves = rec.held_out_residuals(np.arange(rec.n_samples) % 2)
    assert np.sqrt(np.mean(halves**2)) > np.sqrt(np.mean(loo**2))  # predicting from half the data errs more
    with pytest.raises(ValueError, match=r"groups has shape \(3,\)"):
        rec.held_out_residuals([0, 1, 2])


def test_nearest_samples_maps_a_reciprocal_pair_to_the_same_sample(clean):
    rec, judge = clean
    a = rec.nearest_samples(judge.wi[:50], judge.wo[:50])
    b = rec.nearest_samples(judge.wo[:50], judge.wi[:50])
    np.testing.assert_array_equal(a, b)
    assert a.min() >= 0 and a.max() < rec.n_samples


def test_pairs_beyond_the_outermost_samples_are_not_judged(clean):
    rec, judge = clean
    r = rec.held_out_residuals(np.arange(rec.n_samples) % 5)
    inner = ProductJudge(rec, r, np.zeros(rec.n_samples), max_zenith_deg=ZMAX, truth=TRUTH,
                         sampled_zenith_deg=(60.0, 70.0))
    zi = np.degrees(np.arccos(inner.wi[:, 2]))
    zo = np.degrees(np.arccos(inner.wo[:, 2]))
    assert not np.any(inner.judged & ((zi > 60.5) | (zo > 70.5)))
    assert 0.5 < inner.coverage < judge.coverage
    e = inner.judge("r", inner.at(rec))
    assert e.truth_all is not None and e.truth is not None and e.held_out is not None
