"""Textures in every parametrization: the half-diff files, their lookups, symmetries and edges.

A Cook–Torrance model's half-diff matrix (rows ωh on the √θh grid, columns ωd) factorized
and written to EXR, read back and evaluated from the files alone (processing/textures.py).

Tolerances:

- float32 storage: :func:`tests.numerics.float32_texture_atol` ((J + 2)·eps32·|g||h|ᵀ).
- Bilinear against the model: bilinear of the stored textures = Σ W·M̂₃₂ over the stencil's
  cell pairs (weights W ≥ 0 summing to 1), so by the triangle inequality
  |f_tex − f| ≤ max_{W>0} |M̂₃₂ − M| + |Σ W·M − f|: the factorization (and float32) error
  at the cell pairs used, plus the interpolation error of the exact matrix M at that point,
  measured by interpolating M itself (as textures g = M, h = I: g @ h.T = M with no
  rounding). Both terms are measured, not guessed; to show the bound is not trivially loose
  it must beat nearest's error on the same points (RMS) wherever the factorization error is
  small against the interpolation error.
"""

import functools
import warnings

import numpy as np
import pytest

pytest.importorskip("OpenEXR")

import OpenEXR

from processing.factorize import factorize
from processing.geometry import HemisphereGrid, mirror, spherical_to_vector
from processing.matrix import brdf_matrix
from processing.models import CookTorrance
from processing.parametrization import get_parametrization
from processing.textures import IMAGE_AXES, TextureBRDF, TextureSet, read_textures, theta_coordinate, write_textures

from ..numerics import EPS32, EPS64, assert_within, float32_texture_atol, product_sum_atol

MODEL = CookTorrance(0.25, 0.6, 0.25, 1.5, geometry="smith")
HD = get_parametrization("half-diff")
CASES = [(R, J, e) for R in (8, 16) for J in (4, 8) for e in ("zeros", "unknown")]
IDS = [f"R{R}-J{J}-{e}" for R, J, e in CASES]


@functools.lru_cache(maxsize=None)
def matrix(R, model=MODEL, max_zenith_deg=90.0):
    m = brdf_matrix(model, R, parametrization="half-diff", max_zenith_deg=max_zenith_deg)
    m.setflags(write=False)
    return m


@functools.lru_cache(maxsize=None)
def factorization(R, J, empty_as):
    return factorize(matrix(R), J, empty=~HD.valid(R), empty_as=empty_as)


def written(path, fac, **kw) -> TextureSet:
    write_textures(path, fac, parametrization="half-diff", **kw)
    return read_textures(path)


def exact_textures(R, m) -> TextureSet:
    """The matrix itself as textures: g = M, h = I, so g @ h.T = M exactly."""
    n = R * R
    return TextureSet(np.asarray(m), np.eye(n), np.ones(n), R, 90.0, "exact", "", "Y", 0, 1, "linear", 0.0, 0.0,
                      parametrization="half-diff")


def cap_pairs(rng, n, max_zenith_deg=90.0):
    """n direction pairs uniform in solid angle over the cap θ <= max_zenith_deg."""
    ct = rng.uniform(np.cos(np.radians(max_zenith_deg)), 1.0, size=(2, n))
    w = spherical_to_vector(np.arccos(ct), rng.uniform(0, 2 * np.pi, size=(2, n)))
    return w[0], w[1]


def hemisphere(rng, n):
    v = rng.normal(size=(n, 3))
    v[:, 2] = np.abs(v[:, 2])
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def stencil_max(brdf, wi, wo, cell_values):
    """max over the cell pairs that :meth:`TextureBRDF.eval` weights (W > 0) of cell_values."""
    rows, cols, w = brdf.stencil(wi, wo)
    return np.where(w > 0, cell_values[rows[..., :, None], cols[..., None, :]], 0.0).max(axis=(-2, -1))


def rms(e):
    return float(np.sqrt(np.mean(np.square(e))))


@pytest.fixture
def strict():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with np.errstate(all="raise", under="ignore"):
            yield


# --- the files --------------------------------------------------------------------------------------


def test_header_records_the_parametrization_and_describes_the_vectors(tmp_path):
    f = factorization(8, 4, "zeros")
    t = written(tmp_path / "hd.exr", f)
    h = OpenEXR.File(str(tmp_path / "hd.exr"), header_only=True).header()
    assert h["gonio.parametrization"] == "half-diff" == t.parametrization
    assert h["gonio.format_version"] == "2"  # an older reader refuses it rather than take ωh for ωi
    assert h["gonio.image_axes"].startswith(IMAGE_AXES)
    assert "g on the wh grid: theta edges 90.0 deg * (k/R)^2" in h["gonio.image_axes"]
    assert "h on the wd grid: theta uniform over [0, 90.0] deg" in h["gonio.image_axes"]
    assert h["gonio.convention"].startswith("f_r(wi, wo) = sum_j g_j(wh) h_j(wd)")
    assert all(ord(c) < 128 for c in h["gonio.image_axes"] + h["gonio.convention"])
    rg, cg = t.grids
    assert (rg.spacing, cg.spacing, rg.max_zenith, cg.max_zenith) == ("sqrt", "uniform", np.pi / 2, np.pi / 2)
    write_textures(tmp_path / "std.exr", factorize(brdf_matrix(MODEL, 4), 2))
    h = OpenEXR.File(str(tmp_path / "std.exr"), header_only=True).header()
    assert (h["gonio.parametrization"], h["gonio.format_version"], h["gonio.image_axes"]) == ("standard", "1", IMAGE_AXES)
    assert read_textures(tmp_path / "std.exr").parametrization == "standard"
    assert "half-diff" in repr(TextureBRDF(t))


def _rewrite(src, dst, change):
    """Copy an EXR texture file with its gonio.* header changed by ``change(header)``."""
    with OpenEXR.File(str(src), separate_channels=True) as f:
        header = {k: v for k, v in f.header().items() if k.startswith("gonio.")}
        chans = {n: np.array(c.pixels) for n, c in f.channels().items()}
    change(header)
    OpenEXR.File(header, chans).write(str(dst))


def test_files_without_the_attribute_read_as_standard(tmp_path):
    f = factorize(brdf_matrix(MODEL, 6, max_zenith_deg=80.0), 3)
    write_textures(tmp_path / "new.exr", f, max_zenith_deg=80.0)
    _rewrite(tmp_path / "new.exr", tmp_path / "old.exr", lambda h: h.pop("gonio.parametrization"))
    assert "gonio.parametrization" not in OpenEXR.File(str(tmp_path / "old.exr"), header_only=True).header()
    old, new = read_textures(tmp_path / "old.exr"), read_textures(tmp_path / "new.exr")
    assert old.parametrization == "standard"
    wi, wo = hemisphere(np.random.default_rng(3), 500), hemisphere(np.random.default_rng(4), 500)
    for interp in ("nearest", "bilinear"):
        np.testing.assert_array_equal(TextureBRDF(old, interp).eval(wi, wo), TextureBRDF(new, interp).eval(wi, wo))


def test_unknown_or_missing_parametrization_is_refused_in_one_line(tmp_path):
    f = factorization(8, 4, "zeros")
    write_textures(tmp_path / "hd.exr", f, parametrization="half-diff")
    _rewrite(tmp_path / "hd.exr", tmp_path / "odd.exr", lambda h: h.update({"gonio.parametrization": "kautz-mccool"}))
    with pytest.raises(ValueError, match=r"odd\.exr: gonio.parametrization 'kautz-mccool' is unknown") as e:
        read_textures(tmp_path / "odd.exr")
    assert "\n" not in str(e.value)
    _rewrite(tmp_path / "hd.exr", tmp_path / "v2.exr", lambda h: h.pop("gonio.parametrization"))
    with pytest.raises(ValueError, match=r"v2\.exr: header attribute gonio.parametrization is missing"):
        read_textures(tmp_path / "v2.exr")
    with pytest.raises(ValueError, match=r"write_textures: '.*bad\.exr': parametrization must be one of") as e:
        write_textures(tmp_path / "bad.exr", f, parametrization="half_diff")
    assert "\n" not in str(e.value) and not (tmp_path / "bad.exr").exists()


def test_channels_must_share_one_parametrization(tmp_path):
    f = factorization(8, 4, "zeros")
    hd = written(tmp_path / "hd.exr", f)
    write_textures(tmp_path / "std.exr", f)  # the same numbers, declared standard
    std = read_textures(tmp_path / "std.exr")
    with pytest.raises(ValueError, match="one grid and one parametrization"):
        TextureBRDF([hd, std])
    write_textures(tmp_path / "rgb", [f, f], parametrization="half-diff")
    write_textures(tmp_path / "mixed", [f, f])
    (tmp_path / "mixed" / "c1.exr").write_bytes((tmp_path / "rgb" / "c1.exr").read_bytes())
    with pytest.raises(ValueError, match="expected one grid and one parametrization"):
        read_textures(tmp_path / "mixed")
    sets = read_textures(tmp_path / "rgb")
    assert [s.parametrization for s in sets] == ["half-diff"] * 2
    wi, wo, valid = HD.centres(8)
    out = TextureBRDF(sets).eval(wi, wo)
    assert out.shape == valid.shape + (2,)
    assert_within(out[valid][:, 1], f.reconstruct()[valid], float32_texture_atol(f)[valid], "channel 1")


# --- the lookups ------------------------------------------------------------------------------------


def test_theta_coordinate_puts_edges_on_integers_and_centres_on_halves():
    for spacing in ("uniform", "sqrt"):
        for zmax in (np.pi / 2, np.radians(70.0)):
            g = HemisphereGrid(8, zmax, spacing)
            k = np.arange(9)
            # an angle through one multiplication (and a sqrt) and back: a few eps of R
            np.testing.assert_allclose(theta_coordinate(g, g.theta_edges), k, rtol=0, atol=8 * 8 * EPS64)
            np.testing.assert_allclose(theta_coordinate(g, g.theta_centers), k[:-1] + 0.5, rtol=0, atol=8 * 8 * EPS64)
    assert theta_coordinate(HemisphereGrid(4, 1.0, "sqrt"), 2.0) == 4.0  # beyond the grid: clamped


@pytest.mark.parametrize("R,J,empty_as", CASES, ids=IDS)
def test_nearest_reproduces_the_factorization_at_cell_pair_centres(tmp_path, R, J, empty_as):
    f = factorization(R, J, empty_as)
    t = written(tmp_path / "t.exr", f)
    wi, wo, valid = HD.centres(R)
    got = TextureBRDF(t).eval(wi, wo)
    assert 0.5 < valid.mean() < 1
    assert_within(got[valid], f.reconstruct()[valid], float32_texture_atol(f)[valid], "nearest at the centres")
    assert (got[~valid] == 0).all()  # at 90° every empty pair's centre has ωi or ωo below the horizon
    # at the centres bilinear's weights are 1 and 0 up to the round trip through the angles
    bil = TextureBRDF(t, "bilinear").eval(wi, wo)
    assert_within(bil[valid], got[valid], product_sum_atol(t.g, t.h, 64 * EPS64)[valid], "bilinear at the centres")


@pytest.mark.parametrize("R,J,empty_as", CASES, ids=IDS)
def test_bilinear_is_close_to_the_model_and_beats_nearest(tmp_path, R, J, empty_as):
    """Random pairs with θi, θo <= 60°: beyond, the grazing rise of f_r (Fresnel, 1/cos θi
    cos θo near θd = 90°) and the domain's edge are not resolved by R = 8 or 16 cells and
    neither lookup is close."""
    f = factorization(R, J, empty_as)
    t = written(tmp_path / "t.exr", f)
    m = matrix(R)
    wi, wo = cap_pairs(np.random.default_rng(R + J), 2000, 60.0)
    truth = MODEL.eval(wi, wo)
    near, bil = TextureBRDF(t), TextureBRDF(t, "bilinear")
    rows, cols, w = bil.stencil(wi, wo)
    assert rows.shape == cols.shape == (2000, 4) and w.shape == (2000, 4, 4)
    np.testing.assert_allclose(w.sum(axis=(-2, -1)), 1.0, rtol=0, atol=16 * EPS64)
    assert (w >= 0).all()
    got, got_near = bil.eval(wi, wo), near.eval(wi, wo)
    interp = TextureBRDF(exact_textures(R, m), "bilinear").eval(wi, wo)  # Σ W·M: the exact matrix interpolated
    cell_error = (np.abs(f.reconstruct() - m) + float32_texture_atol(f)
                  + 16 * EPS64 * (np.abs(f.g) @ np.abs(f.h).T + np.abs(m)))  # (+ rounding of the sums)
    tol = stencil_max(bil, wi, wo, cell_error) + np.abs(interp - truth)
    assert_within(got, truth, tol, "bilinear against the model")
    err_near, err_bil = np.abs(got_near - truth), np.abs(got - truth)
    assert rms(err_bil) < rms(err_near)
    if f.relative_error <= 1e-3:  # the factorization error small against the interpolation's
        assert rms(tol) < rms(err_near), (rms(tol), rms(err_near))


def test_bilinear_weights_are_linear_in_sqrt_theta_h(tmp_path):
    R = 8
    f = factorization(R, 8, "zeros")  # rank R: exact up to rounding (an isotropic half-diff matrix)
    t = written(tmp_path / "t.exr", f)
    rg, cg = t.grids
    col = 3  # ωd: φd cell 0, θd cell 3
    wd = cg.directions(np.array([col]))[0]
    k2, k3 = R * 1 + 2, R * 1 + 3  # ωh: φh cell 1, θh cells 2 and 3
    v2, v3 = f.reconstruct(np.array([k2, k3]), np.array([col]))[:, 0]
    assert HD.valid(R)[[k2, k3], col].all() and abs(v3 - v2) > 0.05 * abs(v2)
    s2, s3 = np.sqrt(rg.theta_centers[2]), np.sqrt(rg.theta_centers[3])
    bound = (float32_texture_atol(f)[[k2, k3], col].max()
             + product_sum_atol(t.g, t.h, 64 * EPS64)[[k2, k3], col].max())
    bil = TextureBRDF(t, "bilinear")
    for theta in (0.5 * (rg.theta_centers[2] + rg.theta_centers[3]), (0.5 * (s2 + s3)) ** 2, rg.theta_edges[3]):
        wh = spherical_to_vector(theta, rg.phi_centers[1])
        wi, wo = HD.to_pairs(wh, wd)
        b = (np.sqrt(theta) - s2) / (s3 - s2)
        assert_within(bil.eval(wi, wo), (1 - b) * v2 + b * v3, bound, f"bilinear in sqrt(theta) at {theta!r}")
        b_linear = (theta - rg.theta_centers[2]) / (rg.theta_centers[3] - rg.theta_centers[2])
        assert abs(v3 - v2) * abs(b - b_linear) > 10 * bound  # linear in θ would be told apart


def test_bilinear_weights_only_cell_pairs_of_the_domain(tmp_path):
    """Near the domain's edge the stencil reaches structurally empty cell pairs, whose
    texture values are the fit's extension (0, or unconstrained with empty_as="unknown"):
    they get no weight, the rest is renormalized."""
    R = 8
    t = written(tmp_path / "t.exr", factorization(R, 4, "unknown"))
    valid = HD.valid(R)
    wi, wo = hemisphere(np.random.default_rng(13), 3000), hemisphere(np.random.default_rng(14), 3000)
    rows, cols, w = TextureBRDF(t, "bilinear").stencil(wi, wo)
    ok = valid[rows[..., :, None], cols[..., None, :]]
    np.testing.assert_allclose(w.sum(axis=(-2, -1)), 1.0, rtol=0, atol=16 * EPS64)
    mass_inside = np.where(ok, w, 0.0).sum(axis=(-2, -1))
    edge = ~ok.all(axis=(-2, -1)) & (mass_inside > 0)
    assert edge.mean() > 0.1  # many points near the edge at R = 8
    np.testing.assert_allclose(mass_inside[edge], 1.0, rtol=0, atol=16 * EPS64)  # all of it inside
    # no pair of positive weight inside (a pair inside the domain, but at large θh and θd
    # where the cells are coarse against the domain's edge): the plain weights, the
    # textures' values there as nearest has them — a few percent of the pairs at R = 8
    fallback = mass_inside == 0
    assert fallback.mean() < 0.05
    np.testing.assert_allclose(w[fallback].sum(axis=(-2, -1)), 1.0, rtol=0, atol=16 * EPS64)


@pytest.mark.parametrize("interpolation", ["nearest", "bilinear"])
@pytest.mark.parametrize("R,J,empty_as", CASES, ids=IDS)
def test_reciprocity_to_the_factorization_error(tmp_path, R, J, empty_as, interpolation):
    """f(ωi, ωo) vs f(ωo, ωi): the swap keeps ωh and turns φd by 180° — R/2 cells for an
    even R — so both evaluations weight the same matrix entries of a reciprocal model, each
    off by the factorization error at its cell pairs."""
    f = factorization(R, J, empty_as)
    t = written(tmp_path / "t.exr", f)
    m = matrix(R)
    wi, wo = hemisphere(np.random.default_rng(7), 3000), hemisphere(np.random.default_rng(8), 3000)
    brdf = TextureBRDF(t, interpolation)
    ab, ba = brdf.eval(wi, wo), brdf.eval(wo, wi)
    exact = TextureBRDF(exact_textures(R, m), interpolation)
    m_ab, m_ba = exact.eval(wi, wo), exact.eval(wo, wi)
    # the exact matrix, looked up both ways: reciprocal to the rounding of the angles
    np.testing.assert_allclose(m_ab, m_ba, rtol=1e-9, atol=1e-12 * np.abs(m).max())
    cell_error = np.abs(f.reconstruct() - m) + float32_texture_atol(f) + 16 * EPS64 * np.abs(f.g) @ np.abs(f.h).T
    tol = stencil_max(brdf, wi, wo, cell_error) + stencil_max(brdf, wo, wi, cell_error) + np.abs(m_ab - m_ba)
    assert_within(ab, ba, tol, "f(wi, wo) against f(wo, wi)")
    # the check compared different cells: the same ωh row, the φd cell R/2 away
    (r_ab, c_ab), (r_ba, c_ba) = HD.cells(wi, wo, R), HD.cells(wo, wi, R)
    assert np.array_equal(r_ab, r_ba) and np.array_equal((c_ab // R + R // 2) % R, c_ba // R)


@pytest.mark.parametrize("R,J,empty_as", CASES, ids=IDS)
def test_half_vector_textures_do_not_depend_on_phi_h(tmp_path, R, J, empty_as):
    """Isotropy: rows k = R·r1 + r2 with the same θh index r2 are equal to the factorization
    error. With h = V√Σ (hᵀh = Σ, checked), g = M̂ h Σ⁻¹, so
    |g[k, j] − g[k', j]| <= ‖M̂[k] − M̂[k']‖ / √σ_j <= (‖E[k]‖ + ‖E[k']‖ + ‖M[k] − M[k']‖) / √σ_j
    (E = M̂ − M), plus the float32 rounding of the two stored values."""
    f = factorization(R, J, empty_as)
    t = written(tmp_path / "t.exr", f)
    m = matrix(R)
    sigma = f.singular_values
    hh = f.h.T @ f.h
    np.testing.assert_allclose(hh, np.diag(sigma), rtol=0, atol=1e-12 * sigma.max())
    e = np.linalg.norm(f.reconstruct() - m, axis=1).reshape(R, R)  # (r1 φh, r2 θh)
    asym = np.linalg.norm(m.reshape(R, R, -1) - m.reshape(R, R, -1)[:1], axis=2)  # the model's rows, vs φh cell 0
    np.testing.assert_allclose(asym, 0.0, atol=1e-12 * np.abs(m).max() * R)
    g = t.g.reshape(R, R, J)
    bound = ((e + e[:1] + asym)[..., None] / np.sqrt(sigma)
             + EPS32 * (np.abs(g) + np.abs(g[:1])))
    assert_within(g, np.broadcast_to(g[:1], g.shape), bound, "g rows of one theta_h index")
    assert np.ptp(g[0, :, 0]) > 0.1 * np.abs(g[0, :, 0]).max()  # while they do depend on θh


# --- the edges --------------------------------------------------------------------------------------


def test_near_mirror_lobe_is_finite_without_warnings(tmp_path, strict):
    mirror_model = CookTorrance(0.25, 0.6, 1e-3, 1.5, geometry="smith")
    R = 16
    m = matrix(R, mirror_model)
    f = factorize(m, 4, empty=~HD.valid(R))
    t = written(tmp_path / "t.exr", f)
    rng = np.random.default_rng(11)
    wi = hemisphere(rng, 1000)
    wo = np.concatenate([hemisphere(rng, 1000), mirror(wi)])  # random pairs and exact mirror pairs
    wi = np.concatenate([wi, wi])
    wo[-1] = wi[-1] = [0.0, 0.0, 1.0]  # the normal both ways: θh = θd = 0
    for interp in ("nearest", "bilinear"):
        out = TextureBRDF(t, interp).eval(wi, wo)
        assert np.isfinite(out).all()
    ci, co, valid = HD.centres(R)
    assert_within(TextureBRDF(t).eval(ci, co)[valid], f.reconstruct()[valid], float32_texture_atol(f)[valid], "mirror")


def test_grazing_theta_d_near_90_degrees(tmp_path, strict):
    R = 16
    f = factorization(R, 8, "zeros")
    t = written(tmp_path / "t.exr", f)
    phi = np.array([0.3, 2.0, 4.5])[:, None]
    theta = np.pi / 2 - np.array([1e-3, 1e-6, 1e-9, 1e-15])[None, :]  # ωi, ωo opposite, both grazing
    wi = spherical_to_vector(theta, phi)
    wo = spherical_to_vector(theta, phi + np.pi)
    rows, cols, _ = TextureBRDF(t).stencil(wi, wo)
    rows, cols = rows[..., 0], cols[..., 0]
    # ωh at the pole (its φh is rounding noise), ωd in the last θd cell — also where θd
    # rounds to a hair above 90° (where HD.cells says −1: beyond the column grid's edge)
    assert (rows % R == 0).all() and (cols % R == R - 1).all()
    near, bil = TextureBRDF(t).eval(wi, wo), TextureBRDF(t, "bilinear").eval(wi, wo)
    assert_within(near, f.reconstruct()[rows, cols], float32_texture_atol(f)[rows, cols], "nearest at grazing θd")
    assert np.isfinite(bil).all()
    on = np.array([np.cos(0.3), np.sin(0.3), 0.0])  # z exactly 0: on the horizon
    for interp in ("nearest", "bilinear"):
        assert TextureBRDF(t, interp).eval(on, mirror(on)) == 0.0


def test_all_zero_matrix(tmp_path, strict):
    R = 8
    valid = HD.valid(R, 70.0)
    f = factorize(np.zeros((R * R, R * R)), 2, empty=~valid)
    t = written(tmp_path / "t.exr", f, max_zenith_deg=70.0)
    assert not t.g.any() and not t.h.any() and t.relative_error == 0.0
    wi, wo = hemisphere(np.random.default_rng(5), 2000), hemisphere(np.random.default_rng(6), 2000)
    inside = (wi[:, 2] > np.cos(np.radians(70.0))) & (wo[:, 2] > np.cos(np.radians(70.0)))
    for interp in ("nearest", "bilinear"):
        out = TextureBRDF(t, interp).eval(wi, wo)
        assert (out[inside] == 0.0).all() and np.isnan(out[~inside]).all()


def test_a_single_cell(tmp_path, strict):
    m = matrix(1)
    assert m.shape == (1, 1) and HD.valid(1).all()
    f = factorize(m, 1)
    t = written(tmp_path / "t.exr", f)
    wi, wo = hemisphere(np.random.default_rng(9), 500), hemisphere(np.random.default_rng(10), 500)
    for interp in ("nearest", "bilinear"):
        out = TextureBRDF(t, interp).eval(wi, wo)
        assert_within(out, np.full(500, f.reconstruct()[0, 0]), float32_texture_atol(f)[0, 0], f"R = 1, {interp}")


@pytest.mark.parametrize("interpolation", ["nearest", "bilinear"])
def test_beyond_the_max_zenith_is_nan_below_the_horizon_zero(tmp_path, strict, interpolation):
    R, zmax = 8, 60.0
    valid = HD.valid(R, zmax)
    m = matrix(R, MODEL, zmax)
    f = factorize(m, 4, empty=~valid)
    t = written(tmp_path / "t.exr", f, max_zenith_deg=zmax)
    assert t.max_zenith_deg == zmax
    brdf = TextureBRDF(t, interpolation)
    rng = np.random.default_rng(12)
    wi, wo = rng.normal(size=(4000, 3)), rng.normal(size=(4000, 3))  # both hemispheres
    wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    out = brdf.eval(wi, wo)
    below = (wi[:, 2] <= 0) | (wo[:, 2] <= 0)
    c = np.cos(np.radians(zmax))
    beyond = ~below & ((wi[:, 2] < c) | (wo[:, 2] < c))
    assert below.any() and beyond.any() and (~below & ~beyond).any()
    assert (out[below] == 0).all() and np.isnan(out[beyond]).all() and np.isfinite(out[~below & ~beyond]).all()
    nan = np.full(3, np.nan)
    down = np.array([0.0, 0.6, -0.8])
    assert np.isnan(brdf.eval(nan, wo[0])) and np.isnan(brdf.eval(nan, down)) and np.isnan(brdf.eval(down, nan))
    if interpolation == "nearest":
        ci, co, ok = HD.centres(R, zmax)
        assert_within(brdf.eval(ci, co)[ok], f.reconstruct()[ok], float32_texture_atol(f)[ok], "centres at 60°")
        out = brdf.eval(ci, co)[~ok]
        assert np.isnan(out).any() and (out[~np.isnan(out)] == 0).all()
