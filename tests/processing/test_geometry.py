import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from processing.geometry import (
    HemisphereGrid,
    angle_between,
    as_directions,
    half_diff_angles,
    half_diff_to_directions,
    half_vector,
    mirror,
    spherical_to_vector,
    vector_to_spherical,
)

angles = st.tuples(st.floats(0, np.pi / 2), st.floats(-np.pi, np.pi))


@given(angles)
def test_spherical_round_trip(tp):
    theta, phi = tp
    v = spherical_to_vector(theta, phi)
    assert np.isclose(np.linalg.norm(v), 1.0)
    t2, p2 = vector_to_spherical(v)
    assert np.isclose(t2, theta, atol=1e-12)
    if 1e-9 < theta:  # φ is undefined at the pole
        assert np.isclose(np.cos(p2 - phi), 1.0, atol=1e-12)


def test_conventions_normal_is_z():
    assert np.allclose(spherical_to_vector(0.0, 1.0), [0, 0, 1])
    assert np.allclose(spherical_to_vector(np.pi / 2, 0.0), [1, 0, 0], atol=1e-15)
    assert np.allclose(spherical_to_vector(np.pi / 2, np.pi / 2), [0, 1, 0], atol=1e-15)


def test_mirror_and_half_vector():
    wi = spherical_to_vector(0.4, 0.3)
    r = mirror(wi)
    assert np.allclose(r, spherical_to_vector(0.4, 0.3 + np.pi))
    assert np.allclose(half_vector(wi, r), [0, 0, 1])
    # ωi = −ωo: h undefined, documented to be the normal, no warning
    assert np.allclose(half_vector(wi, -wi), [0, 0, 1])


def test_angle_between_is_stable_for_tiny_and_opposite_angles():
    a = np.array([0.0, 0.0, 1.0])
    for eps in (1e-3, 1e-8, 1e-12):
        b = spherical_to_vector(eps, 0.7)
        assert angle_between(a, b) == pytest.approx(eps, rel=1e-9)
        assert angle_between(a, -b) == pytest.approx(np.pi - eps, rel=1e-12)
    # arccos loses it: the reason for the atan2 form
    assert np.arccos(np.dot(a, spherical_to_vector(1e-8, 0.0))) == 0.0


@given(angles, angles)
def test_half_diff_round_trip(a, b):
    wi = spherical_to_vector(*a)
    wo = spherical_to_vector(*b)
    if np.linalg.norm(wi + wo) < 1e-6:
        return
    th, ph, td, pd = half_diff_angles(wi, wo)
    assert 0 <= th <= np.pi / 2 + 1e-12 and 0 <= td <= np.pi / 2 + 1e-12
    assert np.isclose(td, angle_between(wi, half_vector(wi, wo)) , atol=1e-9)
    wi2, wo2 = half_diff_to_directions(th, ph, td, pd)
    assert np.allclose(wi2, wi, atol=1e-9) and np.allclose(wo2, wo, atol=1e-9)


def test_half_diff_of_mirror_configuration():
    wi = spherical_to_vector(0.5, 0.2)
    th, _, td, _ = half_diff_angles(wi, mirror(wi))
    assert th == pytest.approx(0.0, abs=1e-12)
    assert td == pytest.approx(0.5)


def test_grid_sequential_index_matches_the_slides():
    g = HemisphereGrid(4)
    assert g.size == 16
    # k = R·r1 + r2, r1 the φ index, r2 the θ index
    assert g.index(2, 3) == 11
    assert tuple(int(v) for v in g.split(11)) == (2, 3)
    k = np.arange(16)
    assert np.array_equal(g.index(*g.split(k)), k)
    phi, theta = g.angles()
    assert np.allclose(phi[:4], phi[0]) and np.allclose(theta[::4], theta[0])  # θ minor
    assert np.allclose(theta[:4], g.theta_centers)


def test_grid_cell_of_inverts_directions():
    g = HemisphereGrid(7, max_zenith=np.radians(80))
    assert np.array_equal(g.cell_of(g.directions()), np.arange(g.size))
    assert g.cell_of(spherical_to_vector(np.radians(85), 0.0)) == -1
    assert g.cell_of(spherical_to_vector(np.radians(80), 0.0)) >= 0  # the outer edge belongs to the grid


@pytest.mark.parametrize("spacing", ["uniform", "sqrt"])
def test_a_direction_on_a_cell_edge_is_binned_and_looked_up_in_one_cell_whatever_its_last_ulps(spacing):
    # an in-plane pair has φd = π, an edge for even R; sin/cos/atan2 differ in the last ulp
    # between CPUs' SIMD paths, so the edge must not leave the cell to the rounding
    g = HemisphereGrid(8, np.radians(80), spacing)
    edges_phi = np.linspace(0, 2 * np.pi, 9)
    theta_edges = g.theta_edges[1:-1]
    phi = np.concatenate([edges_phi, edges_phi - 2 * np.pi])[:, None] * (1 + np.array([-4, -1, 0, 1, 4]) * 1e-16)
    phi = phi + np.array([-3, 0, 3])[:, None, None] * 1e-16  # absolute ulps too (at φ = 0)
    th = g.theta_centers[2]
    w = spherical_to_vector(th, phi)
    cells = g.cell_of(w)
    expected = g.cell_of(spherical_to_vector(th, np.mod(np.round(phi / (np.pi / 4)) * np.pi / 4, 2 * np.pi)))
    assert np.array_equal(cells, expected)
    assert np.array_equal(g.lookup(w, "nearest")[0][..., 0], cells)
    t = theta_edges[:, None] * (1 + np.array([-2, 0, 2]) * 1e-16)
    wt = spherical_to_vector(t, np.full_like(t, 0.3))
    r2 = g.cell_of(wt) % 8
    assert np.array_equal(r2, np.broadcast_to(np.arange(1, 8)[:, None], t.shape))  # the cell above each edge
    assert np.array_equal(g.lookup(wt, "nearest")[0][..., 0], g.cell_of(wt))


def test_nearest_lookup_and_binning_agree_everywhere_inside_and_differ_only_in_what_is_outside():
    rng = np.random.default_rng(3)
    g = HemisphereGrid(11, np.radians(70), "sqrt")
    w = spherical_to_vector(rng.uniform(0, np.radians(85), 5000), rng.uniform(-np.pi, np.pi, 5000))
    k = g.cell_of(w)
    near = g.lookup(w, "nearest")[0][..., 0]
    inside = k >= 0
    assert np.array_equal(k[inside], near[inside]) and np.all(near[~inside] % 11 == 10)  # clamped to the last ring
    assert g.cell_of(np.array([np.nan, np.nan, np.nan])) == -1


@pytest.mark.parametrize("R,max_zenith", [(1, np.pi / 2), (8, np.pi / 2), (33, np.radians(80))])
def test_grid_solid_angles_sum_to_the_cap(R, max_zenith):
    g = HemisphereGrid(R, max_zenith)
    assert g.solid_angles().sum() == pytest.approx(2 * np.pi * (1 - np.cos(max_zenith)), rel=1e-13)
    assert np.all(g.solid_angles() > 0)


def test_grid_rejects_bad_parameters():
    with pytest.raises(ValueError, match="resolution"):
        HemisphereGrid(0)
    with pytest.raises(ValueError, match="max_zenith"):
        HemisphereGrid(4, max_zenith=2.0)
    with pytest.raises(ValueError, match=r"\[0, 4\)"):
        HemisphereGrid(4).index(4, 0)
    with pytest.raises(ValueError, match=r"\[0, 16\)"):
        HemisphereGrid(4).split(16)


def test_as_directions_normalizes_or_rejects():
    v = as_directions(np.array([0.0, 0.0, 1.0005]))
    assert np.linalg.norm(v) == pytest.approx(1.0, abs=1e-15)
    with pytest.raises(ValueError, match=r"not unit length.*\|v\| = 2"):
        as_directions(np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 2.0]]), "wo")
    with pytest.raises(ValueError, match="shape"):
        as_directions(np.zeros((3, 2)))
    assert np.isnan(as_directions(np.array([np.nan, 0.0, 1.0]))).all()
    assert as_directions(np.array([0, 0, 1], dtype=np.float32)).dtype == np.float32


@pytest.mark.parametrize("bad", [0.0, -5.0, 90.5, float("nan"), float("inf"), None, "eighty"])
def test_a_zenith_limit_outside_0_90_is_one_line_naming_the_caller(bad):
    from processing.geometry import zenith_grid, zenith_limit_deg

    with pytest.raises(ValueError, match=r"^the caller: max_zenith_deg must be in \(0, 90\] degrees, got "):
        zenith_limit_deg(bad, "the caller")
    with pytest.raises(ValueError, match=r"^grid user: max_zenith_deg must be in"):
        zenith_grid(4, bad, who="grid user")


def test_a_zenith_grid_reaches_the_horizon_exactly_at_90():
    from processing.geometry import zenith_grid, zenith_limit_deg, zenith_limit_rad

    assert zenith_limit_deg(np.float32(60), "x") == 60.0 and type(zenith_limit_deg(60, "x")) is float
    assert zenith_limit_rad(90.0) == np.pi / 2 and zenith_limit_rad(45.0) == np.radians(45.0)
    assert zenith_grid(5, 90, who="x") == HemisphereGrid(5, np.pi / 2)
    assert zenith_grid(5, 70.0, "sqrt", who="x") == HemisphereGrid(5, np.radians(70.0), "sqrt")
