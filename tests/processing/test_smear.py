"""processing.smear: box averages along a path, corrected to second order.

The readings here are exact box averages of known functions (computed by a fine
Gauss–Legendre rule in time, s(t) quadratic within each window), so the model's orders can
be checked without noise: exact for cubics at constant speed, a residual falling as w⁴ on
a lobe, the raw bias as w².
"""

from __future__ import annotations

import numpy as np
import pytest
from tests.numerics import EPS64

from processing.smear import desmear, window_moments


def box_averages(f, t_a, T, s_of_t, nodes=40):
    """(1/T) ∫ f(s(t)) dt over each window [t_a, t_a + T] by Gauss–Legendre (exact to rounding
    for the polynomials and far below the tolerances for the Gaussians used)."""
    x, w = np.polynomial.legendre.leggauss(nodes)
    t = t_a[:, None] + 0.5 * T * (x[None, :] + 1.0)
    return 0.5 * (f(s_of_t(t)) * w[None, :]).sum(axis=1)


def constant_speed(n, w, h, s0=0.05):
    """Windows of width w (in s) every h, at constant speed 1 (t = s)."""
    t_a = s0 + h * np.arange(n)
    return t_a, w, lambda t: t


def test_window_moments():
    c, V = window_moments([0.0, 0.2], [0.1, 0.4])
    assert np.allclose(c, [0.05, 0.3]) and np.allclose(V, [0.01 / 12, 0.04 / 12])
    # accelerating from rest: s = t², window [0, 1]: E[s] = 1/3, Var(s) = 1/5 − 1/9
    c, V = window_moments([0.0], [1.0], [0.25])
    assert c[0] == pytest.approx(1 / 3) and V[0] == pytest.approx(1 / 5 - 1 / 9)


def test_a_cubic_at_constant_speed_is_recovered_exactly():
    f = lambda s: 2.0 - 3.0 * s + 5.0 * s**2 - 7.0 * s**3  # noqa: E731
    t_a, T, s_of_t = constant_speed(30, 0.02, 0.025)
    r = box_averages(f, t_a, T, s_of_t)
    out = desmear(r, s_of_t(t_a), s_of_t(t_a + T), np.zeros(30, dtype=int))
    interior = ~out.one_sided
    assert out.corrected.all() and out.one_sided[[0, -1]].all() and interior.sum() == 28
    # exact up to rounding: of r (a few ulp of the values) amplified by the stencil's weights
    tol = 64 * EPS64 * np.abs(r).max() * (1 + 4 * (T / 0.025) ** 2)
    assert np.max(np.abs(out.values[interior] - f(out.s_centre[interior]))) <= tol
    assert np.max(np.abs(r - f(out.s_centre))) > 1e4 * tol  # the raw readings are not


def gaussian(centre=0.5, sigma=0.08):
    return lambda s: 0.1 + np.exp(-0.5 * ((s - centre) / sigma) ** 2)


@pytest.mark.parametrize("accelerating", [False, True])
def test_on_a_lobe_the_residual_falls_as_w4_and_the_raw_bias_as_w2(accelerating):
    f = gaussian()
    errs_raw, errs = [], []
    for w in (0.02, 0.01):
        n = int(0.9 / w)
        h = 1.25 * w  # back to back: 20 ms every 25 ms
        if accelerating:  # s = ½ a t² from rest, reaching s = 0.9 at t = 1
            a = 1.8
            t_a = np.sqrt(2 * 0.05 / a) + 1.25 * w * np.arange(n) * 0.9  # windows in time
            T = w * 0.9
            s_of_t = lambda t: 0.5 * a * t**2  # noqa: E731
            t_a = t_a[s_of_t(t_a + T) < 0.95]
        else:
            t_a, T, s_of_t = constant_speed(n, w, h)
        r = box_averages(f, t_a, T, s_of_t)
        sa, sb, sm = s_of_t(t_a), s_of_t(t_a + T), s_of_t(t_a + T / 2)
        out = desmear(r, sa, sb, np.zeros(len(r), dtype=int), s_mid=sm)
        inner = ~out.one_sided
        errs.append(np.max(np.abs(out.values[inner] - f(out.s_centre[inner]))))
        errs_raw.append(np.max(np.abs(r - f(out.s_centre))))
    assert errs_raw[0] / errs_raw[1] == pytest.approx(4.0, rel=0.15)
    assert errs[0] / errs[1] > 10.0  # fourth order (16) less the stencil's odd terms
    # the residual ≈ (w/σ)⁴ (1/640 + (h/w)²/96) of the peak against the raw (w/σ)²/24: at
    # w/σ = 1/4, 2.5 % of the raw bias (the stencil's h² error is most of it)
    assert errs[0] < 0.06 * errs_raw[0]


def test_the_propagated_variance_is_that_of_the_linear_map():
    rng = np.random.default_rng(3)
    n = 25
    sa = np.sort(rng.uniform(0, 1, n))
    sb = sa + rng.uniform(0.005, 0.02, n)
    seg = np.repeat([0, 1], [12, 13])
    var = rng.uniform(0.5, 2.0, n)
    base = desmear(np.zeros(n), sa, sb, seg, var)
    B = np.stack([desmear(np.eye(n)[j], sa, sb, seg).values for j in range(n)], axis=1)  # the map is linear
    assert np.allclose(base.variances, (B**2) @ var, rtol=1e-12, atol=0)
    assert np.all(B[:12, 12:] == 0) and np.all(B[12:, :12] == 0)  # no stencil across segments
    # back to back at constant speed: the factor (1 + 2c)² + 2c², c = (w/h)²/24
    t_a, T, _ = constant_speed(20, 0.02, 0.025)
    out = desmear(np.zeros(20), t_a, t_a + T, np.zeros(20, dtype=int), np.ones(20))
    c = (0.02 / 0.025) ** 2 / 24
    assert np.allclose(out.variances[1:-1], (1 + 2 * c) ** 2 + 2 * c**2, rtol=1e-9)


def test_ends_segments_and_still_readings():
    f = gaussian(0.3)
    t_a, T, s_of_t = constant_speed(20, 0.02, 0.025)
    sa, sb = s_of_t(t_a), s_of_t(t_a + T)
    r = box_averages(f, t_a, T, s_of_t)
    # two segments, interleaved and reversed: each as if alone
    order = np.concatenate([np.arange(20)[::-1], np.arange(20)])
    seg = np.repeat([0, 1], 20)
    both = desmear(np.concatenate([r[::-1], 2 * r]), sa[order], sb[order], seg)
    alone = desmear(r, sa, sb, np.zeros(20, dtype=int))
    assert np.allclose(both.values[:20][::-1], alone.values, rtol=1e-14)
    assert np.allclose(both.values[20:], 2 * alone.values, rtol=1e-14)
    # uncorrected ends: left as read, flagged
    raw_ends = desmear(r, sa, sb, np.zeros(20, dtype=int), ends="uncorrected")
    assert not raw_ends.corrected[[0, -1]].any() and np.array_equal(raw_ends.values[[0, -1]], r[[0, -1]])
    assert np.array_equal(raw_ends.values[1:-1], alone.values[1:-1])
    # a segment of two readings is left alone
    short = desmear(r[:2], sa[:2], sb[:2], np.zeros(2, dtype=int))
    assert not short.corrected.any() and np.array_equal(short.values, r[:2])
    # still readings after the arrival (w = 0, all at s = 1) are unchanged and serve as one point
    sa2 = np.concatenate([sa, np.ones(5)])
    sb2 = np.concatenate([sb, np.ones(5)])
    r2 = np.concatenate([r, np.full(5, f(1.0))])
    out = desmear(r2, sa2, sb2, np.zeros(25, dtype=int), np.ones(25))
    assert np.array_equal(out.values[20:], r2[20:]) and out.corrected.all() and np.all(out.variances[20:] == 1.0)
    assert not out.one_sided[19]  # the last moving reading has the still point beyond it
    with pytest.raises(ValueError, match="shape"):
        desmear(r, sa[:-1], sb, np.zeros(20, dtype=int))
    with pytest.raises(ValueError, match="ends"):
        desmear(r, sa, sb, np.zeros(20, dtype=int), ends="both")


def test_path_moments_are_exact_across_the_trapezoids_corners():
    from processing.smear import path_moments, trapezoid_corners_s

    L, v, a = 10.0, 20.0, 90.0  # a cruise between two ramps of 0.222 s; s = distance/L
    corners = trapezoid_corners_s(L, v, a)
    t_acc, T = v / a, L / v + v / a
    assert np.allclose(corners, [t_acc, T - t_acc, T])

    def s_of_t(t):
        t = np.clip(t, 0.0, T)
        up = 0.5 * a * t**2
        cruise = 0.5 * a * t_acc**2 + v * (t - t_acc)
        down = L - 0.5 * a * (T - t) ** 2
        return np.where(t <= t_acc, up, np.where(t <= T - t_acc, cruise, down)) / L

    t_a = np.array([0.0, 0.05, 0.2, 0.3, T - 0.25, T - 0.1, T + 0.1])  # ramps, corners, cruise, still
    t_b = t_a + 0.1
    c, V = path_moments(s_of_t, t_a, t_b, corners)
    # a fine reference: the midpoint rule on 200 000 sub-intervals (error ~ 1e-12 here)
    u = (np.arange(200_000) + 0.5) / 200_000
    ts = t_a[:, None] + 0.1 * u[None, :]
    sv = s_of_t(ts)
    c_ref = sv.mean(axis=1)
    V_ref = ((sv - c_ref[:, None]) ** 2).mean(axis=1)
    assert np.allclose(c, c_ref, rtol=0, atol=1e-10)
    assert np.allclose(V, V_ref, rtol=1e-6, atol=1e-16) and V[-1] < 1e-30  # still: rounding of c only
    # inside one ramp the three-fraction moments are the same
    c3, V3 = window_moments(s_of_t(t_a[:1]), s_of_t(t_b[:1]), s_of_t(0.5 * (t_a[:1] + t_b[:1])))
    assert np.allclose(c3, c[:1], rtol=1e-12) and np.allclose(V3, V[:1], rtol=1e-9)
