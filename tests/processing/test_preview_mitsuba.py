"""The preview's sphere rendered by Mitsuba 3 from an exported brdf.bsdf (processing/preview_mitsuba.py),
and its column in the report's previews (acquisition.products.report.preview_section).

Every comparison is the relative L2 error over the sphere (processing.preview.relative_error).
Tolerances:

- **Sampling noise** ν of a Mitsuba image is measured, not assumed: two renders with seeds 0
  and 1 are independent, so ‖a − b‖ / (√2 ‖a‖) estimates it (36 samples a pixel under a
  directional light: ν ≈ 0.13 %, only the wavelengths are random; 64 under the sky: ≈ 0.4 %).
  A bound of 2ν leaves room for the estimate's own scatter (thousands of pixels: a few per cent
  of ν).
- **Bias** of Mitsuba's luminance under its D65 white against our radiance: the wavelength
  quadrature's normalization and float32 (measured 2·10⁻⁴ on the mean); under the sky also the
  bitmap's interpolation between rows (≤ 1.4·10⁻⁴ W/(m² sr) of a radiance ~0.5: 3·10⁻⁴).
  ``BIAS`` = 10⁻³ bounds them.
- **The export's resolution error** as the image shows it, with the view as the file's slice
  direction (Mitsuba's reading): measured at 32 px for Lambert ρ = 0.6 at the default
  resolution, 0.99 % under the point light (one limb pixel, a grazing view, carries most of it)
  and 0.50 % under the environment; ``EXPORT_IMAGE_ERROR`` is that × 1.5.
"""

from __future__ import annotations

import logging
import math
import sys

import numpy as np
import pytest

from processing.models import Lambert
from processing.preview import render_sphere
from processing.rgl_bsdf import RGLBSDF, write_rgl_bsdf

from .test_rgl_bsdf import AnisotropicLobe

SIZE = 32
BIAS = 1e-3
EXPORT_IMAGE_ERROR = {"point": 0.015, "environment": 0.0075}
LAMBERT = Lambert(0.6)


@pytest.fixture(scope="module")
def mi():
    return pytest.importorskip("mitsuba")


@pytest.fixture(scope="module")
def lambert_file(tmp_path_factory):
    return write_rgl_bsdf(tmp_path_factory.mktemp("mitsuba-preview") / "lambert.bsdf", LAMBERT, isotropic=True)


def rel_l2(image, reference) -> float:
    on = np.isfinite(reference)
    assert np.array_equal(on, np.isfinite(image)), "the images cover different pixels"
    return float(np.linalg.norm(image[on] - reference[on]) / np.linalg.norm(reference[on]))


def noise(render, **kw) -> tuple[np.ndarray, float]:
    """(the render at seed 0, its relative sampling noise from a second, independent render)."""
    a, b = render(seed=0, **kw), render(seed=1, **kw)
    return a, rel_l2(b, a) / math.sqrt(2.0)


class ViewAsIncidence:
    """A BRDF read with the view direction as its ωi: how Mitsuba conditions the file (its si.wi)."""

    def __init__(self, brdf):
        self.brdf = brdf

    def eval(self, wi, wo):
        return self.brdf.eval(wo, wi)


@pytest.mark.parametrize("light", ["point", "environment"])
def test_a_lambert_export_renders_in_mitsuba_as_in_our_renderer(mi, lambert_file, light):
    from processing.preview_mitsuba import render_sphere_mitsuba

    image, nu = noise(lambda **kw: render_sphere_mitsuba(lambert_file, size=SIZE, light=light, **kw))
    assert image.shape == (SIZE, SIZE) and 0 < nu < 0.02
    # the same scene: camera, sphere, frame, light and units — our renderer reading the file as Mitsuba does
    as_mitsuba = render_sphere(ViewAsIncidence(RGLBSDF.from_file(lambert_file)), size=SIZE, light=light)
    assert rel_l2(image, as_mitsuba) <= 2 * nu + BIAS
    # and so the Lambertian sphere itself, but for the export's resolution error (the environment: exact for a
    # Lambertian surface, processing.preview's notes)
    truth = render_sphere(LAMBERT, size=SIZE, light=light)
    assert rel_l2(as_mitsuba, truth) <= EXPORT_IMAGE_ERROR[light]
    assert rel_l2(image, truth) <= EXPORT_IMAGE_ERROR[light] + 2 * nu + BIAS


def test_the_point_light_direction_and_irradiance_are_ours(mi, lambert_file):
    """A light from the lower right at E = 2.5 lights what ours lights, 2.5 times as bright."""
    from processing.preview_mitsuba import render_sphere_mitsuba

    kw = dict(size=SIZE, light="point", light_direction=[0.5, -0.3, 0.4], irradiance=2.5)
    image, nu = noise(lambda **s: render_sphere_mitsuba(lambert_file, **kw, **s))
    truth = render_sphere(LAMBERT, **kw)
    assert rel_l2(image, truth) <= EXPORT_IMAGE_ERROR["point"] + 2 * nu + BIAS
    assert np.nanmax(image) == pytest.approx(2.5 * 0.6 / math.pi, rel=EXPORT_IMAGE_ERROR["point"])


def test_an_anisotropic_export_has_our_tangents(mi, tmp_path):
    """Mitsuba's sphere tangents (∂p/∂u about the pole, turned onto +y) are ours (up × n): its render
    of an anisotropic lobe is ours with rotation 0; turned by 5° ours is 9 % away (90°: 77 %)."""
    from processing.preview_mitsuba import render_sphere_mitsuba

    path = write_rgl_bsdf(tmp_path / "lobe.bsdf", AnisotropicLobe(0.1, 0.5, 0.15, 0.4), isotropic=False)
    image, nu = noise(lambda **kw: render_sphere_mitsuba(path, size=SIZE, **kw))
    rgl = ViewAsIncidence(RGLBSDF.from_file(path))
    assert rel_l2(image, render_sphere(rgl, size=SIZE)) <= 2 * nu + BIAS
    assert rel_l2(image, render_sphere(rgl, size=SIZE, rotation_deg=5)) > 20 * (2 * nu + BIAS)


def test_an_rgb_export_renders_in_colour(mi, tmp_path):
    from processing.preview_mitsuba import render_sphere_mitsuba

    path = write_rgl_bsdf(tmp_path / "rgb.bsdf", Lambert([0.7, 0.3, 0.1]), isotropic=True)
    image = render_sphere_mitsuba(path, size=16)
    assert image.shape == (16, 16, 3)
    on = np.isfinite(image[..., 0])
    r, g, b = (float(np.mean(image[on, c])) for c in range(3))
    assert r > 1.5 * g > 1.5 * b > 0  # red, green, blue in the exported order (the D65 white shifts them a little)


def test_the_same_seed_gives_the_same_image_and_the_variant_is_given_back(mi, lambert_file):
    from processing.preview_mitsuba import VARIANT, render_sphere_mitsuba

    before = mi.variant()
    other = next(v for v in ("scalar_rgb", "scalar_mono") if v in mi.variants() and v != VARIANT)
    mi.set_variant(other)
    try:
        a = render_sphere_mitsuba(lambert_file, size=16, light="environment", seed=3)
        assert mi.variant() == other
    finally:
        if before is not None:
            mi.set_variant(before)
    b = render_sphere_mitsuba(lambert_file, size=16, light="environment", seed=3)
    np.testing.assert_array_equal(a, b)


def test_without_mitsuba_nothing_is_rendered_and_a_line_is_logged(lambert_file, monkeypatch, caplog):
    from processing.preview_mitsuba import preview_images_mitsuba, render_sphere_mitsuba

    monkeypatch.setitem(sys.modules, "mitsuba", None)  # `import mitsuba` raises ImportError
    with caplog.at_level(logging.INFO, logger="processing.preview_mitsuba"):
        assert render_sphere_mitsuba(lambert_file, size=16) is None
        assert preview_images_mitsuba(lambert_file, size=16) is None
    assert "Mitsuba 3 is not installed" in caplog.text and str(lambert_file) in caplog.text


def test_bad_input_is_one_line_naming_what(tmp_path, lambert_file):
    from processing.preview_mitsuba import render_sphere_mitsuba

    text = tmp_path / "notes.bsdf"
    text.write_text("not a tensor file")
    cases = [((tmp_path / "missing.bsdf", {}), r"missing\.bsdf: no such file"),
             ((text, {}), r"notes\.bsdf: not a tensor file"),
             ((lambert_file, {"spp": 0}), "spp must be an integer >= 1"),
             ((lambert_file, {"seed": -1}), r"seed must be an integer in \[0, 2\^32\)"),
             ((lambert_file, {"light": "sun"}), "light must be one of"),
             ((lambert_file, {"size": 4}), "size must be an integer >= 8"),
             ((lambert_file, {"light_direction": [0, 0, 0]}), "light_direction must be a non-zero")]
    for (path, kw), match in cases:
        with pytest.raises(ValueError, match=match) as exc:
            render_sphere_mitsuba(path, **{"size": 16, **kw})
        assert "\n" not in str(exc.value)


# ----------------------------------------------------------------------------- the report


def test_the_report_adds_mitsubas_column_and_says_who_rendered_what(mi, lambert_file, tmp_path):
    from acquisition.products.report import MITSUBA_COLUMN, PREVIEW_FIGURE, preview_section

    from .test_preview import png_size

    products = {"brdf.bsdf": RGLBSDF.from_file(lambert_file)}
    plain = preview_section(tmp_path / "plain", products, LAMBERT)
    lines = preview_section(tmp_path / "mitsuba", products, LAMBERT, mitsuba_export=lambert_file)
    text = "\n".join(lines)
    assert MITSUBA_COLUMN not in "\n".join(plain) and "renderers:" not in "\n".join(plain)
    row = next(line for line in text.splitlines() if line.startswith(f"| {MITSUBA_COLUMN} |"))
    point, environment = (float(cell.strip().rstrip("%")) / 100 for cell in row.split("|")[2:4])
    assert point <= 2 * EXPORT_IMAGE_ERROR["point"] and environment <= 2 * EXPORT_IMAGE_ERROR["environment"]
    note = next(line for line in lines if line.startswith("> note: renderers:"))
    assert f'"{MITSUBA_COLUMN}" is Mitsuba {mi.__version__}' in note and "gonio's own" in note
    assert f"![rendered previews]({PREVIEW_FIGURE})" in text
    # one column more: the figure is wider
    assert png_size(tmp_path / "mitsuba" / PREVIEW_FIGURE)[0] > png_size(tmp_path / "plain" / PREVIEW_FIGURE)[0] + 100


def test_the_report_without_mitsuba_says_so(lambert_file, tmp_path, monkeypatch):
    from acquisition.products.report import MITSUBA_COLUMN, preview_section

    monkeypatch.setitem(sys.modules, "mitsuba", None)
    lines = preview_section(tmp_path, {"fit": LAMBERT}, mitsuba_export=lambert_file)
    assert any(line.startswith("> note: lambert.bsdf not rendered in Mitsuba 3: it is not installed") for line in lines)
    assert MITSUBA_COLUMN not in "\n".join(lines)


def test_a_rendered_column_is_judged_like_a_brdf_and_checked(tmp_path):
    """preview_figure's ``rendered``: images made elsewhere, compared with the truth as ours are."""
    from processing.preview import preview_figure

    same = {light: render_sphere(LAMBERT, size=16, light=light, directions=8) for light in ("point", "environment")}
    errors = preview_figure(tmp_path / "p.png", {"grey": Lambert(0.5)}, LAMBERT, size=16, directions=8,
                            rendered={"elsewhere": same})
    assert errors["elsewhere"] == {"point": 0.0, "environment": 0.0} and errors["grey"]["point"] > 0.1
    for bad, match in [({"elsewhere": {"point": same["point"]}}, "must hold a"),
                       ({"elsewhere": {**same, "point": same["point"][:8]}}, "at size 16"),
                       ({"grey": same}, "names both a BRDF and a rendered column"),
                       ({"truth": same}, "'truth' names the truth's column")]:
        with pytest.raises(ValueError, match=match):
            preview_figure(tmp_path / "bad.png", {"grey": Lambert(0.5)}, LAMBERT, size=16, directions=8, rendered=bad)
    assert not (tmp_path / "bad.png").exists()


def test_gonio_process_passes_its_export_to_the_previews(mi, lambert_file, tmp_path):
    """acquisition.products.judgement.previews: the export it wrote gets Mitsuba's column; none without one."""
    import shutil

    from acquisition.products.report import MITSUBA_COLUMN, previews

    shutil.copy(lambert_file, tmp_path / "brdf.bsdf")
    with_export = "\n".join(previews(tmp_path, ["brdf.bsdf"], LAMBERT, {}, LAMBERT, True))
    assert f"| {MITSUBA_COLUMN} |" in with_export and "| brdf.bsdf |" in with_export
    without = "\n".join(previews(tmp_path, [], LAMBERT, {}, LAMBERT, True))
    assert MITSUBA_COLUMN not in without
