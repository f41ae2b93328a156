"""Choosing the representation: every parametrization × domain × fit tried, the one that
meets the request chosen, and why (processing.representation)."""

import numpy as np
import pytest

from processing.geometry import spherical_to_vector
from processing.matrix import BRDFMatrix
from processing.models import CookTorrance, Lambert
from processing.representation import choose_representation, sample_error

DEMO = CookTorrance(0.25, 0.6, 0.25, 1.5, geometry="smith")


def measured(model, n=20000, R=8, seed=1, zmax=80.0):
    rng = np.random.default_rng(seed)
    ti, to = rng.uniform(0, zmax, n), rng.uniform(0, zmax, n)
    pi, po = rng.uniform(0, 360, n), rng.uniform(0, 360, n)
    wi = spherical_to_vector(np.radians(ti), np.radians(pi))
    wo = spherical_to_vector(np.radians(to), np.radians(po))
    f = model.eval(wi, wo)
    mats = {p: BRDFMatrix.from_samples(R, pi, ti, po, to, f, isotropic=True, reciprocal=True, max_zenith_deg=zmax,
                                       parametrization=p) for p in ("standard", "half-diff")}
    return mats, (wi, wo, f)


def test_a_glossy_sample_is_factorized_in_half_diff_and_the_choice_says_why():
    mats, samples = measured(DEMO)
    c = choose_representation(mats, terms=4, samples=samples)
    assert c.chosen.parametrization == "half-diff" and c.matrix is mats["half-diff"]
    assert c.factorization.terms == 4
    assert "lowest error at the samples" in c.why and "standard" in c.why
    std = [x for x in c.candidates if x.parametrization == "standard"]
    assert {x.domain for x in c.candidates} == {"linear", "log"}
    # the slides' matrix is several times worse at the same measurements (scattered samples:
    # both errors include each grid's binning)
    assert min(x.sample_error for x in std) > 2.5 * c.chosen.sample_error, c.candidates
    assert c.chosen.sample_error == pytest.approx(sample_error(c.factorization, c.matrix, samples), rel=1e-12)


def test_a_target_error_is_met_with_the_fewest_terms():
    mats, samples = measured(DEMO)
    c = choose_representation(mats, target_error=0.25, terms=8, samples=samples)
    assert c.chosen.sample_error <= 0.25 and "fewest terms" in c.why
    ran = [x for x in c.candidates if x.ok and x.sample_error <= 0.25]
    assert c.chosen.terms == min(x.terms for x in ran)
    with pytest.raises(ValueError, match=r"no parametrization, domain and fit reaches .* the best is"):
        choose_representation(mats, target_error=1e-9, terms=2, samples=samples)


def test_without_samples_each_matrix_is_scored_by_its_own_error():
    mats, _ = measured(Lambert(0.4))
    c = choose_representation(mats, terms=1)
    assert c.chosen.relative_error < 1e-9  # a Lambertian is rank one in either parametrization
    assert np.isnan(c.chosen.sample_error)


def test_a_candidate_that_cannot_run_is_reported_not_fatal():
    mats, samples = measured(DEMO, n=300, R=8)  # too few samples for some of them
    c = choose_representation(mats, terms=4, samples=samples)
    failed = [x for x in c.candidates if not x.ok]
    assert all(x.note for x in failed)
    assert c.chosen.ok


def test_bad_requests_are_one_line_errors():
    mats, _ = measured(Lambert(0.4), n=2000)
    with pytest.raises(ValueError, match="give terms, target_error"):
        choose_representation(mats)
    with pytest.raises(ValueError, match="domain must be one of"):
        choose_representation(mats, terms=1, domains=["cubic"])


def test_near_ties_go_to_the_first_candidate_tried_never_to_the_clock(monkeypatch):
    # errors within SAME_ERROR_RTOL differ by the last sweeps of a convergence-limited fit
    # (and by CPU rounding): the choice, and so the product, must not turn on them or on time
    import processing.representation as rep

    scores = {("half-diff", "linear"): 0.0237667, ("half-diff", "log"): 0.0237631,
              ("standard", "linear"): 0.29, ("standard", "log"): 0.75}
    seconds = {("half-diff", "linear"): 9.0, ("half-diff", "log"): 0.1, ("standard", "linear"): 0.1,
               ("standard", "log"): 0.1}

    def fake(name, m, domain, fit, *args):
        return rep.Candidate(name, domain, fit, 4, 0.001, seconds[name, domain], "als", "", scores[name, domain]), object()

    monkeypatch.setattr(rep, "_candidate", fake)
    mats, _ = measured(Lambert(0.4), n=2000)
    c = choose_representation({"standard": mats["standard"], "half-diff": mats["half-diff"]}, terms=4, samples=())
    assert (c.chosen.parametrization, c.chosen.domain) == ("half-diff", "linear")
    assert "within 0.1%" in c.why
    scores["half-diff", "log"] = 0.0237667 * (1 - 2 * rep.SAME_ERROR_RTOL)  # a real difference wins
    c = choose_representation({"standard": mats["standard"], "half-diff": mats["half-diff"]}, terms=4, samples=())
    assert (c.chosen.parametrization, c.chosen.domain) == ("half-diff", "log") and "within" not in c.why


def test_an_isotropic_half_diff_matrix_is_factorized_from_its_distinct_rows():
    """Rows repeat over φh: factorizing the R distinct rows gives the R²-row factorization
    (same product, error and singular values to rounding); a row that differs is noticed."""
    from processing.factorize import factorize
    from processing.matrix import BRDFMatrix, CellState, brdf_matrix
    from processing.models import CookTorrance
    from processing.parametrization import get_parametrization
    from processing.representation import _factorize, repeated_rows

    R = 12
    values = brdf_matrix(CookTorrance(0.2, 0.6, 0.25, 1.5), R, parametrization="half-diff", max_zenith_deg=80.0)
    valid = get_parametrization("half-diff").valid(R, 80.0)
    state = np.where(valid, CellState.MEASURED, CellState.EMPTY).astype(np.uint8)
    m = BRDFMatrix(R, 80.0, values, valid.astype(np.int64), np.full(values.shape, np.nan), state, True, True, "half-diff")
    assert repeated_rows(m)
    for domain in ("linear", "log"):
        fast = _factorize(m, 6, domain, "direct", "svd", 0)
        slow = factorize(m, 6, log_domain=domain == "log")
        scale = np.abs(slow.reconstruct()).max()
        np.testing.assert_allclose(fast.reconstruct(), slow.reconstruct(), rtol=0, atol=1e-12 * scale)
        assert fast.relative_error == pytest.approx(slow.relative_error, rel=1e-9)
        np.testing.assert_allclose(fast.singular_values, slow.singular_values, rtol=1e-10)
        assert fast.g.shape == slow.g.shape and fast.terms == 6
    bumped = values.copy()
    bumped[R + 1, np.flatnonzero(valid[R + 1])[0]] *= 1.01  # one φh row no longer a copy
    assert not repeated_rows(BRDFMatrix(R, 80.0, bumped, m.count, m.variance, state, True, True, "half-diff"))
    # the rows are checked, not the flag (a matrix read back from its file lacks it)
    assert repeated_rows(BRDFMatrix(R, 80.0, values, m.count, m.variance, state, False, True, "half-diff"))
    assert not repeated_rows(BRDFMatrix(R, 80.0, values, m.count, m.variance, state, True, True, "standard"))
