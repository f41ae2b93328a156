"""Parametrizations of the BRDF matrix: the maps, the cells, structural emptiness, the
symmetries, binning and factorizing in each (processing.parametrization, matrix, factorize)."""

import warnings

import numpy as np
import pytest

from processing.factorize import factorize
from processing.geometry import spherical_to_vector
from processing.matrix import BRDFMatrix, CellState, brdf_matrix, grid_for
from processing.models import CookTorrance, Lambert
from processing.parametrization import PARAMETRIZATIONS, get_parametrization

HD = get_parametrization("half-diff")
STD = get_parametrization("standard")
#: The demo's material (acquisition/defaults/demo_rig.toml).
DEMO = CookTorrance(0.25, 0.6, 0.25, 1.5, geometry="smith")
EPS = np.finfo(np.float64).eps


def random_pairs(n, seed=0, max_zenith_deg=90.0):
    rng = np.random.default_rng(seed)
    c = np.cos(np.radians(max_zenith_deg))
    wi = spherical_to_vector(np.arccos(rng.uniform(c, 1, n)), rng.uniform(0, 2 * np.pi, n))
    wo = spherical_to_vector(np.arccos(rng.uniform(c, 1, n)), rng.uniform(0, 2 * np.pi, n))
    return wi, wo


def test_the_names_and_a_clear_error_for_others():
    assert set(PARAMETRIZATIONS) == {"standard", "half-diff"}
    with pytest.raises(ValueError, match="'standard', 'half-diff'.*'polar'"):
        get_parametrization("polar")


def test_half_diff_maps_both_ways():
    wi, wo = random_pairs(2000)
    h, d = HD.from_pairs(wi, wo)
    back_i, back_o = HD.to_pairs(h, d)
    # a few rotations and trigonometric round trips, each within a few ulps of 1
    assert np.max(np.abs(back_i - wi)) < 64 * EPS and np.max(np.abs(back_o - wo)) < 64 * EPS
    # the half vector is the normalized sum
    s = wi + wo
    assert np.max(np.abs(h - s / np.linalg.norm(s, axis=-1, keepdims=True))) < 16 * EPS


@pytest.mark.parametrize("name", sorted(PARAMETRIZATIONS))
@pytest.mark.parametrize("R", [1, 4, 7])
def test_every_valid_cell_centre_lies_in_its_own_cell(name, R):
    p = get_parametrization(name)
    wi, wo, valid = p.centres(R, 80.0)
    r, c = p.cells(wi, wo, R, 80.0)
    rows, cols = np.indices(valid.shape)
    assert np.array_equal(r[valid], rows[valid]) and np.array_equal(c[valid], cols[valid])
    assert np.all(r[~valid] == -1) or name == "half-diff"  # half-diff: invalid centres are off the domain


def test_structurally_empty_pairs_have_a_direction_off_the_domain():
    for zmax in (90.0, 60.0):
        wi, wo, valid = HD.centres(8, zmax)
        z = np.cos(np.radians(zmax)) - 1e-12
        inside = (wi[..., 2] >= z) & (wo[..., 2] >= z) & (wi[..., 2] > 0) & (wo[..., 2] > 0)
        assert np.array_equal(valid, inside)
        assert 0 < valid.mean() < 1
    assert STD.valid(8, 60.0).all()


def test_the_standard_parametrization_is_the_slides_grid_unchanged():
    rg, cg = STD.grids(6, 80.0)
    assert rg == cg == grid_for(6, 80.0)
    a = brdf_matrix(DEMO, 6, max_zenith_deg=80.0)
    b = brdf_matrix(DEMO, 6, parametrization="standard", max_zenith_deg=80.0)
    assert np.array_equal(a, b)


def test_the_half_diff_matrix_holds_the_model_at_the_centres_and_zero_where_empty():
    m = brdf_matrix(DEMO, 6, parametrization="half-diff", max_zenith_deg=80.0)
    wi, wo, valid = HD.centres(6, 80.0)
    assert np.array_equal(m[valid], DEMO.eval(wi[valid], wo[valid]))
    assert np.all(m[~valid] == 0.0)


def test_an_isotropic_lobe_does_not_depend_on_phi_h():
    R = 8
    m = brdf_matrix(DEMO, R, parametrization="half-diff")
    valid = HD.valid(R)
    rows = m.reshape(R, R, R * R)  # (φh cell r1, θh cell r2, column)
    ok = valid.reshape(R, R, R * R)
    # the φh cells of one θh give the same BRDF where all are valid (round-off of the maps only)
    spread = np.where(ok.all(axis=0), np.ptp(rows, axis=0), 0.0)
    assert np.max(spread) <= 1e-9 * np.max(np.abs(m))


@pytest.mark.parametrize("isotropic, reciprocal", [(True, False), (False, True), (True, True)])
def test_symmetry_classes_hold_equal_values_of_a_symmetric_model(isotropic, reciprocal):
    R = 6
    m = brdf_matrix(DEMO, R, parametrization="half-diff").reshape(-1)
    valid = HD.valid(R).reshape(-1)
    labels, n = HD.symmetry_classes(R, isotropic, reciprocal)
    assert labels.shape == m.shape and labels.max() == n - 1
    for lab in np.unique(labels[valid])[:200]:
        members = (labels == lab) & valid
        assert np.ptp(m[members]) <= 1e-9 * np.max(np.abs(m)), lab


def test_binning_in_half_diff_reproduces_the_model_and_fills_by_symmetry():
    R = 6
    wi, wo, valid = HD.centres(R, 90.0)
    f = DEMO.eval(wi, wo)
    # samples at the valid centres of the φh cell 0 only: isotropy fills every other φh cell
    pick = valid.copy()
    pick.reshape(R, R, -1)[1:] = False
    theta_i = np.degrees(np.arccos(np.clip(wi[pick][:, 2], -1, 1)))
    theta_o = np.degrees(np.arccos(np.clip(wo[pick][:, 2], -1, 1)))
    phi_i = np.degrees(np.arctan2(wi[pick][:, 1], wi[pick][:, 0]))
    phi_o = np.degrees(np.arctan2(wo[pick][:, 1], wo[pick][:, 0]))
    b = BRDFMatrix.from_samples(R, phi_i, theta_i, phi_o, theta_o, f[pick], isotropic=True,
                                parametrization="half-diff")
    assert b.parametrization == "half-diff" and b.grids == HD.grids(R, 90.0)
    assert np.all(b.state[~valid] == CellState.EMPTY) and np.all(b.values[~valid] == 0.0)
    assert np.all(b.state[pick] == CellState.MEASURED)
    filled = b.state == CellState.SYMMETRY
    assert filled.sum() > 0 and not (b.state == CellState.MISSING).any()
    np.testing.assert_allclose(b.values[b.mask], f[b.mask], rtol=1e-9)
    assert not b.mask[b.empty].any()


def test_a_sample_beside_the_domain_edge_makes_its_cell_measured():
    R = 4
    wi, wo, valid = HD.centres(R, 90.0)
    # a valid pair whose cell centre is not: both directions just above the horizon, opposite
    ti, to = np.radians(85.0), np.radians(85.0)
    a = spherical_to_vector(ti, 0.0)
    b = spherical_to_vector(to, np.radians(100.0))
    r, c = HD.cells(a, b, R, 90.0)
    assert r >= 0 and c >= 0
    m = BRDFMatrix.from_samples(R, [0.0], [85.0], [100.0], [85.0], [0.1], parametrization="half-diff")
    assert m.state[r, c] == CellState.MEASURED and m.values[r, c] == 0.1


# -- factorizing with structurally empty cells ----------------------------------------------------

def test_the_bars_on_the_demo_material_plain_svd():
    """Half-diff J = 4 <= 4 %, J = 8 <= 0.5 % against the slides' matrix at the demo's 80 deg."""
    R = 16
    hd = brdf_matrix(DEMO, R, parametrization="half-diff")
    empty = ~HD.valid(R)
    std = brdf_matrix(DEMO, R, max_zenith_deg=80.0)
    e_hd = {j: factorize(hd, j, empty=empty).relative_error for j in (4, 8)}
    e_std = {j: factorize(std, j).relative_error for j in (4, 8)}
    assert e_hd[4] <= 0.04 and e_hd[8] <= 0.005, e_hd
    assert e_std[4] > 0.6 and e_std[8] > 0.5, e_std


def test_empty_cells_are_never_scored_and_the_completion_leaves_them_out():
    R = 8
    m = brdf_matrix(DEMO, R, parametrization="half-diff", max_zenith_deg=80.0)
    empty = ~HD.valid(R, 80.0)
    junk = np.where(empty, 1e6, m)  # whatever an empty cell holds, it is 0 to factorize
    a, b = factorize(m, 3, empty=empty), factorize(junk, 3, empty=empty)
    assert a.relative_error == b.relative_error
    d = (m - a.reconstruct())[~empty]
    assert a.relative_error == pytest.approx(np.linalg.norm(d) / np.linalg.norm(m[~empty]), rel=1e-12)
    c = factorize(m, 3, empty=empty, empty_as="unknown")
    assert c.method == "als" and c.relative_error < a.relative_error
    with pytest.raises(ValueError, match="empty_as"):
        factorize(m, 3, empty=empty, empty_as="nan")


def test_rows_and_columns_empty_throughout_get_zero_textures():
    R = 8
    m = brdf_matrix(DEMO, R, parametrization="half-diff", max_zenith_deg=60.0)
    empty = ~HD.valid(R, 60.0)
    rows, cols = empty.all(axis=1), empty.all(axis=0)
    assert rows.any()
    for how in ("zeros", "unknown"):
        fac = factorize(m, 2, empty=empty, empty_as=how)
        assert fac.g.shape == (R * R, 2) and np.all(fac.g[rows] == 0) and np.all(fac.h[cols] == 0)
        assert fac.unmeasured == (0, 0)


def test_rows_without_a_measured_cell_beside_empty_ones_get_zero_textures_and_are_counted():
    R = 6
    m = brdf_matrix(DEMO, R, parametrization="half-diff")
    empty = ~HD.valid(R)
    mask = ~empty
    victim = np.flatnonzero(~empty.all(axis=1))[3]
    mask[victim] = False  # a row nobody measured
    fac = factorize(np.where(mask, m, np.nan), 2, mask=mask | empty, empty=empty)
    assert fac.unmeasured[0] == 1 and np.all(fac.g[victim] == 0)
    assert np.isfinite(fac.relative_error)


def test_the_stiff_cases_stay_finite_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        mirror = CookTorrance(0.0, 1.0, 1e-3, 1.5, geometry="smith")  # a near-mirror lobe
        m = brdf_matrix(mirror, 8, parametrization="half-diff")
        assert np.all(np.isfinite(m))
        for how in ("zeros", "unknown"):
            fac = factorize(m, 2, empty=~HD.valid(8), empty_as=how)
            assert np.isfinite(fac.relative_error) and np.isfinite(fac.g).all()
        zero = factorize(np.zeros((16, 16)), 1, empty=~HD.valid(4))  # all zero
        assert zero.relative_error == 0.0
        one = brdf_matrix(Lambert(0.5), 1, parametrization="half-diff")  # a single cell pair
        assert one.shape == (1, 1) and one[0, 0] == pytest.approx(0.5 / np.pi)
        # grazing θd: the last θd column's valid cells hold finite values
        m16 = brdf_matrix(DEMO, 16, parametrization="half-diff")
        grazing = (np.arange(256) % 16) == 15
        assert np.all(np.isfinite(m16[:, grazing]))
        # 90 % of the valid cells missing: the completion still gives finite factors
        rng = np.random.default_rng(3)
        empty = ~HD.valid(8)
        keep = ~empty & (rng.random(empty.shape) < 0.1)
        fac = factorize(np.where(keep, brdf_matrix(DEMO, 8, parametrization="half-diff"), np.nan), 2,
                        mask=keep | empty, empty=empty, tol=1e-6)
        assert np.isfinite(fac.relative_error) and np.isfinite(fac.g).all()


def test_grazing_pairs_find_their_cells():
    """θi = θo a hair below 90° at opposite azimuths: θd is 90° up to rounding, still a cell."""
    t = np.pi / 2 - 1e-9
    for dphi in (np.pi, np.pi / 2, 1e-6):
        wi, wo = spherical_to_vector(t, 0.0), spherical_to_vector(t, dphi)
        r, c = HD.cells(wi, wo, 16, 90.0)
        assert r >= 0 and c >= 0, dphi
