"""Rendered previews (processing/preview.py) and their report section (acquisition.products.report.preview_section).

Analytic references: a Lambertian sphere under a directional light is ρ/π · max(0, n·l) · E; under
the studio environment (a radiance gradient L_e = a + b (up·ω) and a sun) its irradiance has the
closed form E(n) = π a + (2π/3) b (up·n) + E_sun max(0, n·s), which the renderer's quadrature
integrates exactly (its directions' first moment is exact), so both hold to rounding.
"""

from __future__ import annotations

import math
import re
import struct

import numpy as np
import pytest
from tests.numerics import EPS64, assert_within

from processing.models import BRDF, CookTorrance, Lambert, Phong
from processing.preview import (
    POINT_LIGHT_DIRECTION,
    SCATTERED_DIRECTIONS,
    SCATTERED_SIZE,
    STUDIO,
    Environment,
    environment_directions,
    preview_figure,
    preview_settings,
    render_sphere,
    shading_frames,
    sphere_normals,
)

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
DEMO = CookTorrance(0.25, 0.6, 0.25, 1.5)


def png_size(path) -> tuple[int, int]:
    """(width, height) of a real PNG (its IHDR chunk), asserting the signature."""
    data = path.read_bytes()
    assert data.startswith(PNG_SIGNATURE) and data[12:16] == b"IHDR", f"{path} is not a PNG"
    return struct.unpack(">II", data[16:24])


def pixel_normals(size):
    """(mask, n (size, size, 3)) from the pixel centres, written out independently of the module."""
    c = (np.arange(size) + 0.5) / size * 2.0 - 1.0
    x, y = np.meshgrid(c, -c)  # rows run down the image: y from +1 to −1
    r2 = x * x + y * y
    mask = r2 < 1.0
    n = np.stack([x, y, np.sqrt(np.maximum(1.0 - r2, 0.0))], axis=-1)
    return mask, n


class Ward(BRDF):
    """Ward's anisotropic lobe (1992), x and y slopes αx, αy, plus a diffuse term."""

    def __init__(self, kd, ks, ax, ay):
        self._set_params(kd=self._real("kd", kd), ks=self._real("ks", ks), ax=self._real("ax", ax, low_open=True),
                         ay=self._real("ay", ay, low_open=True))

    def _eval(self, wi, wo, cos_i, cos_o, above):
        p = self._params
        h = wi + wo
        h = h / np.linalg.norm(h, axis=-1, keepdims=True)
        q = ((h[..., 0] / p["ax"]) ** 2 + (h[..., 1] / p["ay"]) ** 2) / np.maximum(h[..., 2], 1e-12) ** 2
        norm = 4 * np.pi * p["ax"] * p["ay"] * np.sqrt(np.maximum(cos_i * cos_o, 1e-300))
        return p["kd"] / np.pi + p["ks"] * np.exp(-q) / norm


class NaNOutside(BRDF):
    """A measured-looking BRDF: NaN at or below the horizon (no convention applied) and NaN
    where either zenith exceeds 75° (beyond the data), Lambert elsewhere."""

    channels = None

    def eval(self, wi, wo):
        wi, wo = np.asarray(wi), np.asarray(wo)
        limit = math.cos(math.radians(75.0))
        ok = (wi[..., 2] > limit) & (wo[..., 2] > limit)
        return np.where(ok, 0.5 / np.pi, np.nan)


# ----------------------------------------------------------------------------- analytic images


@pytest.mark.parametrize("albedo", [0.6, [0.2, 0.5, 0.9]])
def test_lambert_sphere_under_the_point_light_is_the_analytic_image(albedo):
    size, E = 48, 2.5
    image = render_sphere(Lambert(albedo), size=size, light="point", irradiance=E)
    mask, n = pixel_normals(size)
    rho = np.asarray(albedo, dtype=float)
    cos = np.maximum(n @ POINT_LIGHT_DIRECTION, 0.0)
    expected = np.where(mask, cos, np.nan)[..., None] * rho / np.pi * E if rho.ndim else np.where(mask, cos, np.nan) * rho / np.pi * E
    assert image.shape == expected.shape
    # a cosine from two orthonormal frames' dot products: a few roundings of numbers <= 1
    assert_within(image, expected, 8 * EPS64 * np.max(rho) / np.pi * E, "Lambert, point light")
    assert np.array_equal(np.isnan(image[..., 0] if image.ndim == 3 else image), ~mask)  # NaN exactly off the sphere


def test_lambert_sphere_in_the_environment_is_the_closed_form_irradiance():
    size, rho, K = 40, 0.7, 64
    image = render_sphere(Lambert(rho), size=size, light="environment", directions=K)
    mask, n = pixel_normals(size)
    a, b = STUDIO.gradient
    sun = np.asarray(STUDIO.sun_direction)
    irradiance = math.pi * a + (2 * math.pi / 3) * b * n[..., 1] + STUDIO.sun_irradiance * np.maximum(n @ sun, 0.0)
    expected = np.where(mask, rho / math.pi * irradiance, np.nan)
    # K quadrature terms summed, heights differenced from numbers <= 1 (environment_directions)
    assert_within(image, expected, 4 * K * EPS64 * np.nanmax(expected), "Lambert, environment")
    # exactness makes the per-pixel turns irrelevant for a diffuse surface
    other = render_sphere(Lambert(rho), size=size, light="environment", directions=K, seed=7)
    assert_within(other, expected, 4 * K * EPS64 * np.nanmax(expected), "Lambert, environment, another seed")


def test_environment_directions_are_a_cosine_quadrature_with_an_exact_first_moment():
    for K in (2, 48, 128):
        d = environment_directions(K)
        assert d.shape == (K, 3)
        assert_within(np.linalg.norm(d, axis=1), np.ones(K), 4 * EPS64, f"unit, K = {K}")
        assert np.all(d[:, 2] > 0)  # every evaluation above the horizon
        assert_within(d.sum(axis=0) / K, [0.0, 0.0, 2.0 / 3.0], 4 * K * EPS64, f"first moment, K = {K}")
    # ∫ cos θ dω = π: (π/K) Σ 1 — and the second moment ∫ cos²θ cos θ dω / π = 1/2 within the stratification
    d = environment_directions(128)
    assert abs(np.mean(d[:, 2] ** 2) - 0.5) < 1e-3


def test_a_glossy_environment_render_is_deterministic_and_converges_with_the_directions():
    size = 32
    a = render_sphere(DEMO, size=size, light="environment", directions=32)
    assert np.array_equal(a, render_sphere(DEMO, size=size, light="environment", directions=32), equal_nan=True)
    mask, n = pixel_normals(size)
    inner = mask & (n[..., 2] > 0.5)  # the limb's grazing lobes are the noisy part (module notes)
    ref = render_sphere(DEMO, size=size, light="environment", directions=2048, seed=5)

    def error(k, seed=0):
        img = render_sphere(DEMO, size=size, light="environment", directions=k, seed=seed)
        return np.linalg.norm(img[inner] - ref[inner]) / np.linalg.norm(ref[inner])

    # a fixed rule: the numbers are the same on every machine (measured 1.4 %, 0.5 %, 0.11 %)
    assert error(32) > error(128) > 2 * error(512)
    assert error(32, seed=1) < 0.05  # another seed: another noise, the same picture


# ----------------------------------------------------------------------------- the tangent frame


def test_shading_frames_are_orthonormal_with_tangents_along_the_circles_of_latitude():
    n = sphere_normals(33)
    f = shading_frames(n)
    assert_within(np.einsum("pij,pkj->pik", f, f), np.broadcast_to(np.eye(3), f.shape), 8 * EPS64, "orthonormal")
    assert_within(np.linalg.det(f), np.ones(len(n)), 8 * EPS64, "right-handed")
    assert_within(f[:, 0, 1], np.zeros(len(n)), 0.0, "tangents horizontal (t ⟂ up)")
    centre = np.argmin(np.linalg.norm(n[:, :2], axis=1))  # the centre pixel of an odd image: n = +z
    assert_within(f[centre], np.eye(3), 8 * EPS64, "the centre's frame is the camera's")


def test_an_anisotropic_brdf_follows_the_tangent_when_turned_about_the_normal():
    size = 40
    along, across = Ward(0.1, 0.5, 0.08, 0.35), Ward(0.1, 0.5, 0.35, 0.08)
    img = render_sphere(along, size=size)
    turned = render_sphere(along, size=size, rotation_deg=90.0)
    # turning the tangent by 90° swaps the lobe's axes: the same image as the swapped model.
    # exp(−q) moves by q·e^(−q)·δq/q <= δq/(e q) for a relative δq of a few roundings: absolute, against the peak
    assert_within(turned, render_sphere(across, size=size), 64 * EPS64 * np.nanmax(img), "Ward turned by 90°")
    on = np.isfinite(img)
    assert np.linalg.norm(turned[on] - img[on]) / np.linalg.norm(img[on]) > 0.1  # and it is another image
    # an isotropic model does not care
    ct = render_sphere(DEMO, size=size)
    assert_within(render_sphere(DEMO, size=size, rotation_deg=90.0), ct, 64 * EPS64 * np.nanmax(ct), "isotropic")


# ----------------------------------------------------------------------------- NaN, grazing, bad input


@pytest.mark.parametrize("light", ["point", "environment"])
def test_no_nan_reaches_the_sphere(light):
    size = 160  # limb pixels with n_z ~ 0.1: grazing views for the 1/cos of Cook–Torrance and Phong
    mask, _ = pixel_normals(size)
    for brdf in (DEMO, Phong(0.1, 0.3, 20.0), NaNOutside()):
        img = render_sphere(brdf, size=size, light=light, directions=16)
        assert np.all(np.isfinite(img[mask])), f"{brdf!r}: {int((~np.isfinite(img[mask])).sum())} non-finite pixels"
        assert np.all(np.isnan(img[~mask]))
        assert np.all(img[mask] >= 0)


def test_values_beyond_the_data_count_as_zero_and_are_noted(tmp_path):
    notes: list[str] = []
    preview_figure(tmp_path / "p.png", {"partial": NaNOutside()}, size=16, directions=8, notes=notes)
    assert len(notes) == 2 and all(re.search(r"partial, (point|environment): \d+ of \d+ evaluations", n) for n in notes)
    mask, n = pixel_normals(16)
    img = render_sphere(NaNOutside(), size=16)
    # beyond 75° from the normal the view has no data: those pixels are dark, the others Lambert's
    inside = mask & (n[..., 2] > math.cos(math.radians(75.0)) + 1e-9) & (n @ POINT_LIGHT_DIRECTION > math.cos(math.radians(75.0)) + 1e-9)
    assert np.all(img[mask & (n[..., 2] < math.cos(math.radians(75.0)) - 1e-9)] == 0)
    assert np.all(img[inside] > 0)


@pytest.mark.parametrize("kwargs, message", [
    (dict(size=4), "size must be an integer >= 8"),
    (dict(size=8.5), "size must be an integer >= 8"),
    (dict(size=True), "size must be an integer >= 8"),
    (dict(light="sun"), "light must be one of 'point', 'environment', got 'sun'"),
    (dict(light="environment", directions=7), "count must be an even integer >= 2"),
    (dict(light_direction=(0, 0, 0)), "light_direction must be a non-zero finite 3-vector"),
    (dict(irradiance=-1.0), "irradiance must be a finite number >= 0"),
    (dict(rotation_deg=float("nan")), "rotation_deg must be a finite angle"),
])
def test_bad_input_is_a_one_line_value_error(kwargs, message):
    with pytest.raises(ValueError, match=re.escape(message)) as exc:
        render_sphere(DEMO, **kwargs)
    assert "\n" not in str(exc.value)


def test_bad_brdfs_and_environments_are_one_line_value_errors(tmp_path):
    for call, message in ((lambda: render_sphere(object()), "brdf must have an eval(wi, wo) method"),
                          (lambda: render_sphere(lambda wi, wo: wi), "brdf must have an eval(wi, wo) method"),
                          (lambda: Environment(nadir=-0.1), "nadir must be a finite number >= 0"),
                          (lambda: Environment(sun_direction=(0, 0, 2)), "sun_direction must be a unit 3-vector"),
                          (lambda: preview_figure(tmp_path / "x.png", {}), "no BRDF to render"),
                          (lambda: preview_figure(tmp_path / "x.png", {"truth": DEMO}, DEMO), "'truth' names"),
                          (lambda: preview_figure(tmp_path / "x.png", {"a": DEMO}, size=2), "size must be")):
        with pytest.raises(ValueError, match=re.escape(message)) as exc:
            call()
        assert "\n" not in str(exc.value)
    assert not (tmp_path / "x.png").exists()  # nothing written half-way

    class Wrong:
        def eval(self, wi, wo):
            return np.zeros((len(wi), 2, 2))

    with pytest.raises(ValueError, match=r"Wrong.eval returned shape \(\d+, 2, 2\)"):
        render_sphere(Wrong(), size=8)


# ----------------------------------------------------------------------------- the figure


def test_the_figure_is_a_png_with_zero_error_for_the_truth_and_positive_for_a_perturbed_model(tmp_path):
    path = tmp_path / "figures" / "preview.png"
    rough = CookTorrance(0.25, 0.6, 0.32, 1.5)
    errors = preview_figure(path, {"same": CookTorrance(0.25, 0.6, 0.25, 1.5), "perturbed": rough,
                                   "rgb": Lambert([0.2, 0.5, 0.9])}, truth=DEMO, size=32, directions=16)
    width, height = png_size(path)
    assert width > 400 and height > 400
    assert errors["same"] == {"point": 0.0, "environment": 0.0}
    assert all(e > 0.01 for e in errors["perturbed"].values())
    assert all(e > 0.1 for e in errors["rgb"].values())  # three channels against a grey truth: each compared
    without = preview_figure(tmp_path / "alone.png", {"a": DEMO, "b": rough}, size=16, directions=8)
    assert without == {} and png_size(tmp_path / "alone.png")[0] > 200


def test_a_figure_with_a_scattered_reconstruction_is_rendered_smaller():
    from processing.geometry import spherical_to_vector
    from processing.scattered import ScatteredBRDF

    rng = np.random.default_rng(3)
    t = np.degrees(np.arccos(rng.uniform(0.2, 1.0, (2, 400))))
    p = rng.uniform(0, 360, (2, 400))
    f = DEMO.eval(spherical_to_vector(np.radians(t[0]), np.radians(p[0])),
                  spherical_to_vector(np.radians(t[1]), np.radians(p[1])))
    rec = ScatteredBRDF.from_samples(p[0], t[0], p[1], t[1], f, isotropic=True, reciprocal=True, neighbours=20)
    assert preview_settings([DEMO, rec])[:2] == (SCATTERED_SIZE, SCATTERED_DIRECTIONS)
    assert preview_settings([DEMO])[:2] != (SCATTERED_SIZE, SCATTERED_DIRECTIONS)
    img = render_sphere(rec, size=16, light="environment", directions=8)  # any object with eval renders
    mask, _ = pixel_normals(16)
    assert np.all(np.isfinite(img[mask])) and np.nanmax(img) > 0


# ----------------------------------------------------------------------------- the report


def test_the_preview_section_without_products_or_truth(tmp_path):
    from acquisition.products.report import PREVIEW_FIGURE, preview_section

    assert preview_section(tmp_path, {}) == ["## Rendered previews", "", "> note: no product to render", ""]
    lines = preview_section(tmp_path, {"fit": DEMO})
    assert f"![rendered previews]({PREVIEW_FIGURE})" in lines and "| product |" not in "\n".join(lines)
    png_size(tmp_path / PREVIEW_FIGURE)


def test_the_preview_section_without_matplotlib_is_a_note(tmp_path, monkeypatch):
    import importlib.util

    from acquisition.products.report import PREVIEW_FIGURE, preview_section

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "matplotlib" else real(name, *a))
    lines = preview_section(tmp_path, {"fit": DEMO}, DEMO)
    assert any("matplotlib is not installed" in row for row in lines)
    assert not (tmp_path / PREVIEW_FIGURE).exists()
