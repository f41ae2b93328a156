"""Isotropic (θh, θd, φd) tables from measurements: binning, variance, states, symmetries,
interpolated evaluation as a BRDF."""

import numpy as np
import pytest

from processing.geometry import half_diff_angles, half_diff_to_directions, spherical_to_vector
from processing.isotropic import IsotropicTable
from processing.matrix import CellState
from processing.models import CookTorrance, Lambert, Phong

CT = CookTorrance(0.25, 0.6, 0.25, 1.5, geometry="smith")
SHAPE = (16, 16, 16)
EPS = np.finfo(np.float64).eps


def uniform_samples(n, seed, max_zenith_deg=90.0):
    """(φi, θi, φo, θo) [deg] uniform in solid angle on the hemisphere (up to the limit)."""
    rng = np.random.default_rng(seed)
    c = np.cos(np.radians(max_zenith_deg))
    ti = np.degrees(np.arccos(rng.uniform(c, 1, n)))
    to = np.degrees(np.arccos(rng.uniform(c, 1, n)))
    return rng.uniform(0, 360, n), ti, rng.uniform(-180, 540, n), to


def directions(pi, ti, po, to):
    return (spherical_to_vector(np.radians(ti), np.radians(pi)), spherical_to_vector(np.radians(to), np.radians(po)))


def centre_cosines(shape, period=np.pi):
    """cos θi, cos θo at the bin centres from the closed form (written out independently of
    the module): ωi·n, ωo·n = cos θh cos θd ∓ sin θh sin θd cos φd."""
    n_h, n_d, n_p = shape
    th = ((np.arange(n_h) + 0.5) / n_h) ** 2 * np.pi / 2
    td = (np.arange(n_d) + 0.5) / n_d * np.pi / 2
    pd = (np.arange(n_p) + 0.5) / n_p * period
    th, td, pd = np.meshgrid(th, td, pd, indexing="ij")
    a, b = np.cos(th) * np.cos(td), np.sin(th) * np.sin(td) * np.cos(pd)
    return a - b, a + b


@pytest.fixture(scope="module")
def dense():
    """Dense random samples of CT binned, with the model's table at the bin centres."""
    pi, ti, po, to = uniform_samples(300_000, seed=1)
    f = CT.eval(*directions(pi, ti, po, to))
    return IsotropicTable.from_samples(pi, ti, po, to, f, shape=SHAPE), IsotropicTable.from_model(CT, SHAPE), f.size


def test_bin_means_approach_the_model_within_the_bins_own_spread(dense):
    table, model, n_total = dense
    ok = (table.count >= 20) & (model.state != CellState.EMPTY)  # the model has no value at an edge bin's centre
    assert ok.sum() > 1000
    s = np.sqrt(table.variance[ok] * table.count[ok])  # the samples' standard deviation in the bin
    diff = np.abs(table.values[ok] - model.values[ok])
    # The mean estimates f averaged over the bin, the model table holds f at the centre: the
    # gap is the variation of f across the bin. For f nearly linear across a bin, with the
    # samples spread over it, the bias is at most half its range, √3·s (a uniform spread of
    # half-width a has s = a/√3), plus the sampling error, 4 standard errors s/√n at most.
    bound = (np.sqrt(3) + 4 / np.sqrt(table.count[ok])) * s
    assert np.all(diff <= bound)
    # bins where f is constant (θh so large that D vanishes: f = kd/π) give zero spread and
    # the exact value
    assert np.any(s == 0) and np.all(diff[s == 0] == 0)


def test_bin_means_converge_within_their_standard_errors(dense):
    table, _, _ = dense
    pi, ti, po, to = uniform_samples(300_000, seed=2)
    other = IsotropicTable.from_samples(pi, ti, po, to, CT.eval(*directions(pi, ti, po, to)), shape=SHAPE)
    ok = (table.count >= 20) & (other.count >= 20)
    se = np.sqrt(table.variance[ok] + other.variance[ok])
    # two independent sample sets estimate the same bin average: 5 standard errors (over
    # ~2000 bins a Gaussian exceeds it with probability ~1e-3; the seeds are fixed)
    assert np.all(np.abs(table.values[ok] - other.values[ok]) <= 5 * se)


def test_counts_sum_to_the_samples_kept(dense):
    table, _, n_total = dense
    assert table.count.sum() == table.n_samples == n_total  # every sample binned
    measured = table.state == CellState.MEASURED
    assert np.all(table.count[measured] > 0) and np.all(table.count[~measured] == 0)
    # every sample is in a MEASURED bin — a few grazing pairs in bins whose centre is below
    # the horizon, which their data make measured rather than structurally empty
    pi, ti, po, to = uniform_samples(300_000, seed=1)
    ih, idd, ip = table.bin_index(*directions(pi, ti, po, to))
    assert np.all(table.state[ih, idd, ip] == CellState.MEASURED)
    _, _, centre_valid = IsotropicTable.centres(table.shape, table.reciprocal, table.max_zenith_deg)
    assert np.any(measured & ~centre_valid)


def test_variance_of_a_constant_bin_is_exactly_zero():
    pi, ti, po, to = uniform_samples(5000, seed=3, max_zenith_deg=80)
    for c in (0.1, 1 / 3, 7e-5, 1e8 + 0.1):  # values whose sums round
        t = IsotropicTable.from_samples(pi, ti, po, to, np.full(5000, c), shape=(6, 6, 6))
        m = t.state == CellState.MEASURED
        assert np.all(t.values[m] == c)
        several = m & (t.count > 1)
        assert several.sum() > 20 and np.all(t.variance[several] == 0.0)
        assert np.all(np.isnan(t.variance[m & (t.count == 1)]))


def test_variance_does_not_cancel_for_large_offsets():
    pi, ti, po, to = uniform_samples(20_000, seed=4, max_zenith_deg=80)
    rng = np.random.default_rng(5)
    x = 1e8 + rng.normal(0.0, 1.0, 20_000)
    t = IsotropicTable.from_samples(pi, ti, po, to, x, shape=(4, 4, 4))
    cell = np.ravel_multi_index(t.bin_index(*directions(pi, ti, po, to)), t.shape)
    for b in np.flatnonzero(t.count.ravel() > 100)[:10]:
        xb = x[cell == b]
        ref = np.var(xb, ddof=1) / xb.size  # numpy's two-pass variance
        # a mean off by δ changes M2 by n·δ², relative δ²/s² (s = 1); δ <= n·eps·1e8 (a naive
        # sum) bounds it by (n·eps·1e8)², ~1e-9 here; summing n squares adds n·eps (and numpy's
        # reference as much). Σx² − n·x̄² would be off by ~n·eps·1e16 ≫ M2 ≈ n.
        assert t.variance.ravel()[b] == pytest.approx(ref, rel=(xb.size * EPS * 1e8) ** 2 + 2 * xb.size * EPS)


def test_given_variances_give_the_variance_of_the_mean():
    pi, ti, po, to = uniform_samples(3000, seed=6, max_zenith_deg=80)
    v = np.random.default_rng(7).uniform(0.0, 2.0, 3000)
    t = IsotropicTable.from_samples(pi, ti, po, to, np.ones(3000), variances=v, shape=(4, 4, 4))
    cell = np.ravel_multi_index(t.bin_index(*directions(pi, ti, po, to)), t.shape)
    m = (t.state == CellState.MEASURED).ravel()
    ref = np.bincount(cell, weights=v, minlength=t.state.size) / np.maximum(t.count.ravel(), 1) ** 2
    np.testing.assert_allclose(t.variance.ravel()[m], ref[m], rtol=1e-13)


def test_nearest_is_exact_at_bin_centres_and_linear_reproduces_them():
    table = IsotropicTable.from_model(CT, SHAPE)
    wi, wo, valid = IsotropicTable.centres(SHAPE)
    nearest = table.with_interpolation("nearest")
    np.testing.assert_array_equal(nearest.eval(wi[valid], wo[valid]), table.values[valid])
    # linear: the centre's coordinates come back through directions and angles with a few
    # ulps of error, which weights a neighbour by as much: atol 1e-12 of the table's range
    np.testing.assert_allclose(table.eval(wi[valid], wo[valid]), table.values[valid], rtol=0,
                               atol=1e-12 * table.values.max())
    # the same at another φh (isotropy: φh is not a coordinate of the table)
    th, td, pd = np.meshgrid(*IsotropicTable.centre_angles(SHAPE), indexing="ij")
    wi2, wo2 = half_diff_to_directions(th, 1.234, td, pd)
    np.testing.assert_array_equal(nearest.eval(wi2[valid], wo2[valid]), table.values[valid])


def test_linear_eval_is_close_to_the_model_and_second_order_in_the_bin_width():
    pi, ti, po, to = uniform_samples(20_000, seed=8, max_zenith_deg=60)
    wi, wo = directions(pi, ti, po, to)
    away = half_diff_angles(wi, wo)[0] > np.radians(10)  # outside the lobe's core (m = 0.25 ≈ 14°)
    ref = CT.eval(wi, wo)
    err = {}
    for n in (32, 64):
        table = IsotropicTable.from_model(CT, (n, n, n))
        lin = np.abs(table.eval(wi, wo) - ref) / ref
        near = np.abs(table.with_interpolation("nearest").eval(wi, wo) - ref) / ref
        assert np.all(np.isfinite(lin))
        err[n] = lin[away].max(), np.median(lin), np.median(near)
    assert err[32][0] < 1e-2 and err[32][1] < err[32][2] / 4
    # halving the bins quarters the interpolation error (second order: 4×, asked 3×) and only
    # halves the nearest-bin error (first order: 2×, asked at most 3×)
    assert err[64][0] < err[32][0] / 3 and err[64][1] < err[32][1] / 3
    assert err[64][2] > err[32][2] / 3


def test_reciprocity_fold_puts_swapped_pairs_in_the_same_bin():
    pi, ti, po, to = uniform_samples(20_000, seed=9)
    f = CT.eval(*directions(pi, ti, po, to))
    a = IsotropicTable.from_samples(pi, ti, po, to, f, shape=SHAPE)
    b = IsotropicTable.from_samples(po, to, pi, ti, f, shape=SHAPE)
    np.testing.assert_array_equal(a.count, b.count)
    np.testing.assert_array_equal(a.values, b.values)
    wi, wo = directions(pi, ti, po, to)
    for x, y in zip(a.bin_index(wi, wo), a.bin_index(wo, wi)):
        np.testing.assert_array_equal(x, y)
    # without reciprocity the table spans 360° and the swap moves φd by 180°: n_p/2 bins
    full = IsotropicTable.from_samples(pi, ti, po, to, f, shape=SHAPE, reciprocal=False)
    ih, idd, ip = full.bin_index(wi, wo)
    jh, jd, jp = full.bin_index(wo, wi)
    np.testing.assert_array_equal(ih, jh)
    np.testing.assert_array_equal(idd, jd)
    np.testing.assert_array_equal(jp, (ip + SHAPE[2] // 2) % SHAPE[2])
    assert full.period == 2 * np.pi and a.period == np.pi
    # the folded table evaluates reciprocally: exactly by bins; interpolated up to the
    # rounding of φd and φd + π (a few ulps of a coordinate, weighting a neighbour as much)
    near = a.with_interpolation("nearest")
    np.testing.assert_array_equal(near.eval(wi, wo), near.eval(wo, wi))
    np.testing.assert_allclose(a.eval(wi, wo), a.eval(wo, wi), rtol=1e-12)


@pytest.mark.parametrize("max_zenith_deg", [90.0, 60.0])
def test_structurally_empty_bins_are_empty_not_missing(max_zenith_deg):
    pi, ti, po, to = uniform_samples(300, seed=10, max_zenith_deg=max_zenith_deg)
    t = IsotropicTable.from_samples(pi, ti, po, to, np.ones(300), shape=SHAPE, max_zenith_deg=max_zenith_deg)
    ci, co = centre_cosines(SHAPE)
    limit = np.cos(np.radians(max_zenith_deg))
    inside = (ci > max(limit, 0.0)) & (co > max(limit, 0.0)) if max_zenith_deg < 90 else (ci > 0) & (co > 0)
    np.testing.assert_array_equal(t.state == CellState.EMPTY, ~inside & (t.count == 0))  # data make a bin measured
    if max_zenith_deg == 90:
        # θh = 46.5°, θd = 53.4° (bins 11, 9): θh + θd > 90°, so empty at φd ≈ 0 (bin 0, 5.6°)
        # and valid at φd ≈ 90° (bin 8, 95.6°: tan θh tan θd |cos φd| = 0.14 < 1)
        assert t.state[11, 9, 0] == CellState.EMPTY and t.state[11, 9, 8] != CellState.EMPTY
    missing = t.state == CellState.MISSING
    np.testing.assert_array_equal(missing, inside & (t.count == 0))
    empty = t.state == CellState.EMPTY
    assert np.all(t.values[empty] == 0) and np.all(np.isnan(t.values[missing]))
    assert np.all(np.isnan(t.variance[empty]))


def test_a_table_with_most_bins_missing_gives_nan_only_where_no_corner_has_data():
    pi, ti, po, to = uniform_samples(120, seed=11)
    f = CT.eval(*directions(pi, ti, po, to))
    t = IsotropicTable.from_samples(pi, ti, po, to, f, shape=SHAPE)
    valid = t.state != CellState.EMPTY
    assert np.count_nonzero(t.state == CellState.MISSING) >= 0.9 * np.count_nonzero(valid)
    wi, wo = directions(*uniform_samples(20_000, seed=12))
    lin = t.eval(wi, wo)  # warnings are errors (pytest config): none from the empty corners
    near = t.with_interpolation("nearest").eval(wi, wo)
    # the 8 corners of each query, from the layout (written out here): centres at integers
    n_h, n_d, n_p = SHAPE
    th, _, td, pd = half_diff_angles(wi, wo)
    u = [np.clip(np.sqrt(th / (np.pi / 2)) * n_h - 0.5, 0, n_h - 1), np.clip(td / (np.pi / 2) * n_d - 0.5, 0, n_d - 1),
         np.mod(pd, np.pi) / np.pi * n_p - 0.5]
    lo = [np.minimum(np.floor(u[0]), n_h - 2), np.minimum(np.floor(u[1]), n_d - 2), np.floor(u[2])]
    avail = t.available
    has, lows, highs = np.zeros(wi.shape[0], bool), np.full(wi.shape[0], np.inf), np.full(wi.shape[0], -np.inf)
    for a in (0, 1):
        for b in (0, 1):
            for c in (0, 1):
                w = (np.where(a, u[0] - lo[0], 1 - u[0] + lo[0]) * np.where(b, u[1] - lo[1], 1 - u[1] + lo[1])
                     * np.where(c, u[2] - lo[2], 1 - u[2] + lo[2]))
                idx = ((lo[0] + a).astype(int), (lo[1] + b).astype(int), (lo[2] + c).astype(int) % n_p)
                ok = avail[idx] & (w > 0)
                has |= ok
                lows = np.where(ok, np.minimum(lows, t.values[idx]), lows)
                highs = np.where(ok, np.maximum(highs, t.values[idx]), highs)
    np.testing.assert_array_equal(np.isnan(lin), ~has)
    assert has.mean() > 0.2
    # a renormalized weighted mean lies between the available corners' values
    assert np.all((lin[has] >= lows[has] * (1 - 4 * EPS)) & (lin[has] <= highs[has] * (1 + 4 * EPS)))
    ih, idd, ip = t.bin_index(wi, wo)
    np.testing.assert_array_equal(np.isnan(near), ~avail[ih, idd, ip])
    assert np.all(np.isfinite(lin[~np.isnan(near)]))  # the containing bin is always a corner


def test_a_near_mirror_lobe_stays_finite():
    sharp = CookTorrance(0.25, 0.6, 1e-3, 1.5, geometry="smith")
    t = IsotropicTable.from_model(sharp, SHAPE)
    assert np.all(np.isfinite(t.values)) and t.values.max() > 1e4
    pi, ti, po, to = uniform_samples(20_000, seed=13)
    wi, wo = directions(pi, ti, po, to)
    s = IsotropicTable.from_samples(pi, ti, po, to, sharp.eval(wi, wo), shape=SHAPE)
    assert np.all(np.isfinite(s.values[s.available]))
    # exact mirror pairs and pairs a hair off it, at several incidences
    theta = np.radians(np.linspace(0, 85, 18))
    mi = spherical_to_vector(theta, 0.3)
    mo = spherical_to_vector(theta, 0.3 + np.pi)
    off = spherical_to_vector(theta + 1e-9, 0.3 + np.pi)
    for table in (t, t.with_interpolation("nearest"), s):
        for a, b in ((wi, wo), (mi, mo), (mi, off)):
            f = table.eval(a, b)
            assert np.all(f[np.isfinite(f)] >= 0)
    # the model's table has a value near every pair within 80° (NaN only where all corners
    # straddle the horizon, module notes)
    inner = (wi[:, 2] > np.cos(np.radians(80))) & (wo[:, 2] > np.cos(np.radians(80)))
    assert np.all(np.isfinite(t.eval(wi[inner], wo[inner])))
    # at the mirror configuration θh is clamped to the first bin centre (0.088°, 1.5 m):
    # a large finite value, never beyond the table's largest
    f = t.eval(mi, mo)
    assert np.all(np.isfinite(f)) and np.all(f > 100) and np.all(f <= t.values.max() * (1 + 4 * EPS))


def test_mirror_symmetry_fills_from_the_mirror_bin():
    pi, ti, po, to = uniform_samples(100_000, seed=14, max_zenith_deg=80)
    wi, wo = directions(pi, ti, po, to)
    phi_d = np.mod(half_diff_angles(wi, wo)[3], np.pi)
    half = phi_d < np.pi / 2  # measure only φd in [0, 90°)
    f = CT.eval(wi, wo)
    args = (pi[half], ti[half], po[half], to[half], f[half])
    plain = IsotropicTable.from_samples(*args, shape=SHAPE)
    t = IsotropicTable.from_samples(*args, shape=SHAPE, mirror=True)
    n_p = SHAPE[2]
    assert np.all(plain.count[:, :, n_p // 2:] == 0)
    sym = t.state == CellState.SYMMETRY
    assert sym[:, :, n_p // 2:].sum() > 500 and not sym[:, :, :n_p // 2].any()
    mirrored = t.values[:, :, ::-1]
    np.testing.assert_array_equal(t.values[sym], mirrored[sym])
    np.testing.assert_array_equal(t.count[sym], t.count[:, :, ::-1][sym])
    # measured bins are never overwritten
    m = plain.state == CellState.MEASURED
    np.testing.assert_array_equal(t.values[m], plain.values[m])
    assert t.fraction(CellState.SYMMETRY) == pytest.approx(sym.mean())


def test_channels_and_the_brdf_conventions():
    rgb = CookTorrance([0.1, 0.2, 0.3], 0.6, 0.25, 1.5)
    t = IsotropicTable.from_model(rgb, (8, 8, 8))
    assert t.values.shape == (8, 8, 8, 3) and t.channels == 3
    pi, ti, po, to = uniform_samples(2000, seed=15)
    wi, wo = directions(pi, ti, po, to)
    f = rgb.eval(wi, wo)
    s = IsotropicTable.from_samples(pi, ti, po, to, f, shape=(8, 8, 8), variances=np.zeros_like(f))
    assert s.values.shape == (8, 8, 8, 3) and s.eval(wi, wo).shape == (2000, 3)
    grey = IsotropicTable.from_samples(pi, ti, po, to, f[:, 1], shape=(8, 8, 8))
    m = s.available
    np.testing.assert_allclose(s.values[..., 1][m], grey.values[m], rtol=4 * EPS)
    up, below = np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.6, -0.8])
    for table in (t, grey):
        np.testing.assert_array_equal(table.eval(below, up), 0.0)
        assert np.all(np.isnan(table.eval(np.full(3, np.nan), up)))
        with pytest.raises(ValueError, match="unit length"):
            table.eval(2 * up, up)
    assert t.eval(up.astype(np.float32), up.astype(np.float32)).dtype == np.float32


def test_beyond_the_zenith_limit_is_nan_and_below_the_horizon_zero():
    t = IsotropicTable.from_model(Lambert(0.5), (8, 8, 8), max_zenith_deg=60)
    up = np.array([0.0, 0.0, 1.0])
    at70 = spherical_to_vector(np.radians(70), 0.0)
    assert np.isnan(t.eval(at70, up)) and np.isnan(t.eval(up, at70))
    assert t.eval(spherical_to_vector(np.radians(95), 0.0), up) == 0
    assert t.eval(spherical_to_vector(np.radians(30), 1.0), up) == pytest.approx(0.5 / np.pi, rel=1e-14)


def test_from_model_follows_the_models_reciprocity_and_refuses_non_finite_values():
    assert not IsotropicTable.from_model(Phong(0.1, 0.5, 10.0), (4, 4, 8)).reciprocal
    assert IsotropicTable.from_model(CT, (4, 4, 8)).reciprocal

    class Bad(Lambert):
        def _eval(self, wi, wo, cos_i, cos_o, above):
            return np.where(cos_i > 0.5, np.nan, 0.1)

    with pytest.raises(ValueError, match=r"non-finite value\(s\) at bin centres"):
        IsotropicTable.from_model(Bad(0.5), (4, 4, 8))


@pytest.mark.parametrize("change, match", [
    (lambda a: a.update(theta_i_deg=a["theta_i_deg"][:-1]), r"theta_i_deg has shape \(9,\); expected one value per sample"),
    (lambda a: a["phi_o_deg"].__setitem__(3, np.nan), r"phi_o_deg has 1 non-finite entries, first at sample 3"),
    (lambda a: a["values"].__setitem__(5, np.inf), r"values has 1 non-finite entries, first at sample 5"),
    (lambda a: a["theta_o_deg"].__setitem__(2, 91.0), r"1 sample\(s\) have theta_o_deg outside \[0, 90\] \(first: sample 2"),
    (lambda a: a.update(variances=-np.arange(10.0)), r"9 negative variances, first at sample 1"),
    (lambda a: a.update(variances=np.ones(3)), r"variances has shape \(3,\)"),
    (lambda a: a.update(values=np.ones((10, 2, 2))), r"values has shape \(10, 2, 2\)"),
    (lambda a: a.update(shape=(4, 0, 4)), r"shape must be three integers"),
    (lambda a: a.update(max_zenith_deg=95), r"max_zenith_deg must be in \(0, 90\]"),
    (lambda a: a.update(interpolation="cubic"), r"interpolation must be one of linear, nearest"),
])
def test_from_samples_validates_in_one_line(change, match):
    pi, ti, po, to = uniform_samples(10, seed=16)
    kwargs = dict(phi_i_deg=pi, theta_i_deg=ti, phi_o_deg=po, theta_o_deg=to, values=np.ones(10), shape=(4, 4, 4))
    change(kwargs)
    with pytest.raises(ValueError, match=match) as err:
        IsotropicTable.from_samples(**kwargs)
    assert "\n" not in str(err.value)


def test_a_merl_table_read_nearest_is_merls_own_lookup():
    """IsotropicTable.from_merl is MERL's layout: "nearest" gives MERLBRDF's values bit for
    bit, invalid bins as the MERLBRDF reads them (NaN: MISSING; zero: 0)."""
    from processing.merl import MERLBRDF, tabulate

    table = tabulate(CookTorrance(0.2, 0.5, 0.2, 1.5))
    table[:, 3, 40, :] = -1.0  # a row of invalid bins
    rng = np.random.default_rng(5)
    th, td, pd = rng.uniform(0, np.pi / 2, 3000), rng.uniform(0, np.pi / 2, 3000), rng.uniform(0, np.pi, 3000)
    wi, wo = half_diff_to_directions(th, np.zeros_like(th), td, pd)
    up = (wi[:, 2] > 0) & (wo[:, 2] > 0)
    for invalid in ("nan", "zero"):
        merl = MERLBRDF(table, invalid=invalid)
        iso = IsotropicTable.from_merl(merl, "nearest")
        a, b = merl.eval(wi[up], wo[up]), iso.eval(wi[up], wo[up])
        assert np.array_equal(a, b, equal_nan=True)
        lin = IsotropicTable.from_merl(merl, "linear").eval(wi[up], wo[up])
        assert np.all(np.isfinite(lin)) if invalid == "zero" else np.any(np.isfinite(lin))
