"""acquisition.designs.adaptive_model: the lobe fit and its fallback, the warp that crowds
placements near the fitted peak, and the water-filling that sends samples where the error
mass is."""

import numpy as np

from acquisition.designs.adaptive_model import LobeWarp, fit_lobe, lobe_warp


def test_a_failed_fit_falls_back_to_the_sqrt_warp(caplog):
    from processing.photocell import PhotocellBRDF

    class Samples:
        phi_i = theta_i = phi_o = theta_o = np.zeros(40)
        brdf = PhotocellBRDF(np.zeros(40), np.zeros(40), np.ones(40, dtype=bool))

    assert fit_lobe(Samples) is None and "no lobe" in caplog.text
    warp = lobe_warp(None, 0.7)
    th = np.linspace(0, np.pi / 2, 7)
    np.testing.assert_allclose(warp(th), np.sqrt(th / (np.pi / 2)), atol=1e-12)


def test_the_lobe_warp_crowds_placements_near_the_peak():
    warp = LobeWarp(0.1, 0.7)
    th = warp.inverse(np.linspace(0, 1, 101))
    # 70 % of the mass in the lobe (RMS slope 0.1: θh within a few tenths of a radian)
    assert warp(np.arctan(0.3)) > 0.7
    np.testing.assert_allclose(warp(th), np.linspace(0, 1, 101), atol=1e-3)


def test_water_filling_sends_samples_where_the_error_mass_is():
    from acquisition.designs.adaptive_model import allocate

    E = np.array([0.0, 1.0, 4.0, 1.0])
    n = np.array([5.0, 5.0, 5.0, 20.0])
    a = allocate(E, n, 30, 4.0 / 3.0)
    assert a.sum() == 30 and a[0] == 0
    # the same error mass spread over more samples already gets fewer; the largest mass the most
    assert a[2] > a[1] > a[3]
    # discrete optimality of Σ E (n/(n + a))^γ: no region gains more from one more sample than a
    # funded region loses by giving up one
    def cost(k):
        return E * (n / (n + k)) ** (4 / 3)

    loss = np.where(a > 0, cost(a - 1) - cost(a), np.inf)
    gain = cost(a) - cost(a + 1)
    assert gain.max() <= loss.min()
    np.testing.assert_array_equal(a, allocate(E, n, 30, 4.0 / 3.0))


def test_decisions_see_their_numbers_to_six_significant_digits():
    from acquisition.designs.adaptive_model import DECISION_DIGITS, round_significant

    assert DECISION_DIGITS == 6
    assert round_significant(0.123456789) == 0.123457 and round_significant(-98765.4321) == -98765.4
    assert round_significant(1.000000000001) == round_significant(0.9999999999999) == 1.0
    x = np.array([3.14159265e-12, 0.0, np.inf, -np.inf, np.nan, 2.5e7])
    got = round_significant(x)
    np.testing.assert_array_equal(got[:4], [3.14159e-12, 0.0, np.inf, -np.inf])  # 0 and non-finite kept
    assert np.isnan(got[4]) and got[5] == 2.5e7 and isinstance(round_significant(2.0), float)


def test_nothing_to_allocate_or_no_error_allocates_nothing():
    from acquisition.designs.adaptive_model import allocate

    E, n = np.array([1.0, 2.0]), np.array([3.0, 0.0])  # an empty region counts as one sample
    assert allocate(E, n, 0, 4 / 3).tolist() == [0, 0]
    assert allocate(np.zeros(2), n, 10, 4 / 3).tolist() == [0, 0]
    a = allocate(E, n, 1, 4 / 3)
    assert a.sum() == 1 and a.dtype == np.int64


def test_without_a_lobe_the_warp_is_merls_sqrt_spacing_and_repr_says_which():
    for warp in (LobeWarp(None, 0.7), LobeWarp(0.2, 0.0)):  # no fit, or no weight on it
        th = np.linspace(0, np.pi / 2, 9)
        np.testing.assert_allclose(warp(th), np.sqrt(th / (np.pi / 2)), atol=1e-12)
        np.testing.assert_allclose(warp.inverse(warp(th)), th, atol=1e-3)
    assert repr(LobeWarp(0.1, 0.7)) == "LobeWarp(roughness=0.1, lobe_weight=0.7)"
    assert repr(LobeWarp(None, 0.7)) == "LobeWarp(roughness=None, lobe_weight=0)"
    assert lobe_warp({"roughness": 0.1}, 0.7)(0.3) == LobeWarp(0.1, 0.7)(0.3)
