"""Texture images and OpenEXR files: layout, exact metadata, round trip, reconstruction."""

import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("OpenEXR")

import OpenEXR

from processing.factorize import factorize
from processing.matrix import brdf_matrix, grid_for
from processing.models import CookTorrance
from processing.textures import INDEXING, TextureBRDF, from_images, read_textures, to_images, write_textures

from ..numerics import EPS64, assert_within, float32_texture_atol, product_sum_atol

MODEL = CookTorrance(0.2, 0.7, 0.3, 1.5)


def hemisphere(rng, n):
    v = rng.normal(size=(n, 3))
    v[:, 2] = np.abs(v[:, 2])
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def test_images_are_phi_by_theta():
    R, J = 5, 2
    g = np.arange(R * R * J, dtype=float).reshape(R * R, J)
    img = to_images(g, R)
    assert img.shape == (J, R, R)
    for r1, r2, j in [(0, 0, 0), (3, 1, 1), (4, 4, 0), (1, 3, 1)]:
        assert img[j, r1, r2] == g[R * r1 + r2, j]  # row = φ index, column = θ index
    np.testing.assert_array_equal(from_images(img), g)
    with pytest.raises(ValueError, match=r"expected a factor of shape \(N = R² = 25, J\)"):
        to_images(np.zeros((24, 2)), R)


def test_round_trip_of_one_file_and_exact_metadata(tmp_path):
    R = 10
    m = brdf_matrix(MODEL, R, max_zenith_deg=80.0)
    f = factorize(m, 3)
    path = tmp_path / "ct.exr"
    assert write_textures(path, f, max_zenith_deg=80.0, source=repr(MODEL)) == [path]
    t = read_textures(path)
    np.testing.assert_array_equal(t.g, f.g.astype(np.float32))
    np.testing.assert_array_equal(t.h, f.h.astype(np.float32))
    np.testing.assert_array_equal(t.sigma, f.singular_values)  # exact: stored as strings
    assert t.relative_error == f.relative_error and t.max_zenith_deg == 80.0
    assert (t.resolution, t.terms, t.method, t.domain, t.channel) == (R, 3, "svd", "linear", "Y")
    assert t.source == repr(MODEL)
    header = OpenEXR.File(str(path), header_only=True).header()
    assert header["gonio.indexing"] == INDEXING == "k = R*r1 + r2 (r1 phi, r2 theta)"
    assert sorted(k for k in OpenEXR.File(str(path), separate_channels=True).channels()) == \
        ["g0", "g1", "g2", "h0", "h1", "h2"]
    assert list(tmp_path.iterdir()) == [path]  # no temp file left behind


def test_texture_brdf_reproduces_g_h_at_the_cells_of_random_directions(tmp_path):
    R = 12
    m = brdf_matrix(MODEL, R, max_zenith_deg=80.0)
    f = factorize(m, 4)
    write_textures(tmp_path / "t.exr", f, max_zenith_deg=80.0)
    brdf = TextureBRDF.from_files(tmp_path / "t.exr")
    rng = np.random.default_rng(0)
    wi, wo = hemisphere(rng, 2000), hemisphere(rng, 2000)
    got = brdf.eval(wi, wo)
    grid = grid_for(R, 80.0)
    ki, ko = grid.cell_of(wi), grid.cell_of(wo)
    inside = (ki >= 0) & (ko >= 0)
    assert 0.6 < inside.mean() < 0.9 and np.isnan(got[~inside]).all()  # beyond 80°: never measured
    t = read_textures(tmp_path / "t.exr")
    # the same (widened float32) textures, summed in another order (einsum vs BLAS)
    rows, cols = ki[inside], ko[inside]
    assert_within(got[inside], (t.g @ t.h.T)[rows, cols], product_sum_atol(t.g, t.h, EPS64)[rows, cols], "g @ h.T")
    ref = f.reconstruct()[rows, cols]
    assert_within(got[inside], ref, float32_texture_atol(f)[rows, cols], "float32 textures")


def test_rgb_directory_round_trip_adds_a_channel_axis(tmp_path):
    R = 8
    rgb = CookTorrance([0.1, 0.3, 0.5], 0.6, 0.25, 1.5)
    facs = factorize(brdf_matrix(rgb, R), 2)
    paths = write_textures(tmp_path / "tex", facs, source="rgb")
    assert [p.name for p in paths] == ["R.exr", "G.exr", "B.exr"]
    sets = read_textures(tmp_path / "tex")
    assert [s.channel for s in sets] == ["R", "G", "B"] and all(s.channel_count == 3 for s in sets)
    brdf = TextureBRDF(sets)
    grid = grid_for(R)
    k = np.array([0, 5, 17, 63])
    w = grid.directions(k)
    out = brdf.eval(w[:, None, :], w[None, :, :])
    assert out.shape == (4, 4, 3)
    for c in range(3):
        assert_within(out[..., c], facs[c].reconstruct()[np.ix_(k, k)], float32_texture_atol(facs[c], k, k), f"channel {c}")


def test_log_domain_textures_reconstruct_in_the_linear_domain(tmp_path):
    R = 8
    m = brdf_matrix(CookTorrance(0.05, 1.0, 0.05, 1.5), R, max_zenith_deg=70.0)
    f = factorize(m, 3, log_domain=True)
    write_textures(tmp_path / "log.exr", f, max_zenith_deg=70.0)
    t = read_textures(tmp_path / "log.exr")
    assert t.domain == "log" and t.epsilon == f.epsilon
    grid = grid_for(R, 70.0)
    w = grid.directions()
    assert_within(TextureBRDF(t).eval(w[:, None], w[None, :]), f.reconstruct(), float32_texture_atol(f), "log domain")


def test_bilinear_agrees_at_centres_wraps_in_phi_and_is_continuous(tmp_path):
    R = 8
    f = factorize(brdf_matrix(MODEL, R), 3)
    write_textures(tmp_path / "t.exr", f)
    t = read_textures(tmp_path / "t.exr")
    near, bil = TextureBRDF(t), TextureBRDF(t, interpolation="bilinear")
    grid = grid_for(R)
    w = grid.directions()
    # at a centre the bilinear weights are 1 and 0 to within a few eps64 (the directions went
    # through trigonometry and back), then the same J products are summed
    assert_within(bil.eval(w[:, None], w[None, :]), near.eval(w[:, None], w[None, :]),
                  product_sum_atol(t.g, t.h, 16 * EPS64), "bilinear at the centres")
    # Across φ = 0 (the seam between the last and first φ cells) bilinear is continuous …
    th = 0.6
    a = np.array([np.sin(th) * np.cos(-1e-9), np.sin(th) * np.sin(-1e-9), np.cos(th)])
    b = np.array([np.sin(th) * np.cos(1e-9), np.sin(th) * np.sin(1e-9), np.cos(th)])
    wo = grid.directions(np.array([9]))[0]
    assert bil.eval(a, wo) == pytest.approx(float(bil.eval(b, wo)), rel=1e-6)
    # … and halfway between two centres it is their mean.
    mid = 0.5 * (grid.theta_centers[2] + grid.theta_centers[3])
    phi0 = grid.phi_centers[1]
    wm = np.array([np.sin(mid) * np.cos(phi0), np.sin(mid) * np.sin(phi0), np.cos(mid)])
    cells = np.array([R + 2, R + 3])
    expected = 0.5 * f.reconstruct()[cells, 9].sum()
    bound = 0.5 * float32_texture_atol(f)[cells, 9].sum() + product_sum_atol(t.g, t.h, 16 * EPS64)[cells, 9].sum()
    assert_within(bil.eval(wm, wo), expected, bound, "bilinear halfway between centres")


def test_below_horizon_is_zero_and_nan_stays_nan(tmp_path):
    f = factorize(brdf_matrix(MODEL, 4), 1)
    write_textures(tmp_path / "t.exr", f)
    brdf = TextureBRDF.from_files(tmp_path / "t.exr", interpolation="bilinear")
    up, down = np.array([0.0, 0.6, 0.8]), np.array([0.0, 0.6, -0.8])
    assert brdf.eval(up, down) == 0.0 and brdf.eval(down, up) == 0.0
    assert np.isnan(brdf.eval(np.array([np.nan] * 3), up))
    assert np.isfinite(brdf.eval(up, up))


def test_a_failed_write_leaves_the_old_file_and_no_temp_file(tmp_path, monkeypatch):
    path = tmp_path / "t.exr"
    f = factorize(brdf_matrix(MODEL, 4), 1)
    write_textures(path, f)
    before = path.read_bytes()

    class Broken:  # OpenEXR.File that dies half-way through writing
        def __init__(self, header, channels):
            pass

        def write(self, name):
            with open(name, "wb") as fh:
                fh.write(b"partial")
            raise OSError("disk full")

    monkeypatch.setattr(OpenEXR, "File", Broken)
    with pytest.raises(OSError, match="disk full"):
        write_textures(path, factorize(brdf_matrix(MODEL, 4), 2))
    assert path.read_bytes() == before and list(tmp_path.iterdir()) == [path]


def test_reader_names_what_is_wrong(tmp_path):
    plain = tmp_path / "plain.exr"
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION}, {"Y": np.zeros((4, 4), np.float32)}).write(str(plain))
    with pytest.raises(ValueError, match="header attribute gonio.format is missing"):
        read_textures(plain)
    f = factorize(brdf_matrix(MODEL, 4), 2)
    write_textures(tmp_path / "ok.exr", f)
    header = OpenEXR.File(str(tmp_path / "ok.exr"), header_only=True).header()
    header = {k: v for k, v in header.items() if k.startswith("gonio.")}
    header["gonio.terms"] = 3  # claims a term whose images are not there
    chans = {n: np.array(c.pixels) for n, c in OpenEXR.File(str(tmp_path / "ok.exr"), separate_channels=True).channels().items()}
    OpenEXR.File(header, chans).write(str(tmp_path / "bad.exr"))
    with pytest.raises(ValueError, match="gonio.sigma has 2 values for 3 terms"):
        read_textures(tmp_path / "bad.exr")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="no .exr files"):
        read_textures(tmp_path / "empty")
    with pytest.raises(FileNotFoundError):
        read_textures(tmp_path / "missing.exr")


def test_writer_validates(tmp_path):
    f = factorize(np.ones((10, 10)), 1)  # N = 10 is not a square grid
    with pytest.raises(ValueError, match=r"expected both \(N, J\) with N = R²"):
        write_textures(tmp_path / "t.exr", f)
    g = factorize(brdf_matrix(MODEL, 4), 1)
    with pytest.raises(ValueError, match="goes to an .exr file"):
        write_textures(tmp_path / "t.png", g)
    with pytest.raises(ValueError, match="need 2 distinct channel names"):
        write_textures(tmp_path / "d", [g, g], channels=["a", "a"])


def test_importing_processing_does_not_import_openexr():
    code = "import sys, processing, processing.matrix, processing.factorize; print('OpenEXR' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "False"
