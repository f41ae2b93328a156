"""RGL .bsdf export (processing.rgl_bsdf): the file against its source BRDF, the file as Mitsuba 3
reads it, bad input (the tensor file format itself: test_tensor_file.py).

Errors of the export are measured as the cos²θi-weighted relative L2 error over 10⁴ direction
pairs drawn uniformly in solid angle up to 80° zenith (:func:`export_error`).
"""

import numpy as np
import pytest

from processing.geometry import spherical_to_vector
from processing.models import BRDF, CookTorrance, Lambert, directional_albedo
from processing.rgl_bsdf import (
    ANISOTROPIC_RESOLUTION,
    ISOTROPIC_RESOLUTION,
    RGLBSDF,
    RGLResolution,
    read_tensor_file,
    write_rgl_bsdf,
)
from processing.scattered import ScatteredBRDF
from processing.spectral import RGBUpsampling, luminance_weights
from processing.tensor_file import TensorFileError, write_tensor_file

from ..numerics import EPS32

N_PAIRS = 10_000
MAX_ZENITH_DEG = 80.0

#: The export's error against its source at the default resolution. It is the error of
#: interpolating between the file's nodes — at the nodes themselves the file gives back f_r to
#: one float32 rounding (test_nodes_are_reproduced_to_float32) — so the bars are measured, not
#: derived from a precision: the largest value found over four draws of the pairs (seeds 5,
#: 6, 12, 13), × ~1.35 for other draws: Cook–Torrance m = 0.3: 2.35–2.93 %, m = 0.5:
#: 2.00–2.65 %, Lambert 0.62–0.74 % (a few grazing pairs, where f_r is largest and changes
#: fastest, dominate). Resolution-limited: doubling the θi slices and the warped grid halves it,
#: halving them triples it (docs/export.md).
EXPORT_ERROR = {"cook-torrance m=0.3": 0.04, "cook-torrance m=0.5": 0.035, "lambert": 0.01}
MODELS = {
    "cook-torrance m=0.3": CookTorrance(0.1, 0.9, 0.3, 1.5),
    "cook-torrance m=0.5": CookTorrance(0.05, 0.95, 0.5, 1.5),
    "lambert": Lambert(0.6),
}


def random_pairs(seed, n=N_PAIRS, max_zenith_deg=MAX_ZENITH_DEG):
    """(ωi, ωo), each uniform in solid angle over the cap θ <= max_zenith_deg."""
    rng = np.random.default_rng(seed)

    def cap():
        z = rng.uniform(np.cos(np.radians(max_zenith_deg)), 1.0, n)
        phi = rng.uniform(-np.pi, np.pi, n)
        s = np.sqrt(1.0 - z * z)
        return np.stack([s * np.cos(phi), s * np.sin(phi), z], axis=-1)

    return cap(), cap()


def export_error(estimate, truth, wi):
    """sqrt(Σ cos²θi (f̂ − f)² / Σ cos²θi f²)."""
    w = wi[..., 2] ** 2
    estimate, truth = np.asarray(estimate, dtype=float), np.asarray(truth, dtype=float)
    if truth.ndim > w.ndim:
        w = w[..., None]
    return float(np.sqrt(np.sum(w * (estimate - truth) ** 2) / np.sum(w * truth**2)))


class Recorder:
    """Passes a BRDF through and keeps the pairs it was asked for (the export's nodes)."""

    def __init__(self, brdf):
        self.brdf, self.calls = brdf, []

    def eval(self, wi, wo):
        f = self.brdf.eval(wi, wo)
        self.calls.append((np.array(wi), np.array(wo), np.array(f)))
        return f


class AnisotropicLobe(BRDF):
    """Test-only anisotropic BRDF: kd/π + ks·D(h)/(4 (ωi·h) max(cos θi, cos θo)), D an
    elliptical Beckmann distribution (slopes αx along x, αy along y; the Ashikhmin–Shirley
    denominator keeps grazing values bounded)."""

    def __init__(self, kd, ks, alpha_x, alpha_y):
        self._set_params(kd=kd, ks=ks, alpha_x=alpha_x, alpha_y=alpha_y)

    def _eval(self, wi, wo, cos_i, cos_o, above):
        p = {k: float(v) for k, v in self._params.items()}
        h = wi + wo
        h = h / np.linalg.norm(h, axis=-1, keepdims=True)
        hz = np.maximum(h[..., 2], 1e-6)
        slope2 = (h[..., 0] / p["alpha_x"]) ** 2 + (h[..., 1] / p["alpha_y"]) ** 2
        d = np.exp(-slope2 / hz**2) / (np.pi * p["alpha_x"] * p["alpha_y"] * hz**4)
        dot = np.maximum(np.einsum("...i,...i->...", wi, h), 1e-6)
        return p["kd"] / np.pi + p["ks"] * d / (4 * dot * np.maximum(np.maximum(cos_i, cos_o), 1e-6))


@pytest.fixture(scope="module")
def exports(tmp_path_factory):
    folder = tmp_path_factory.mktemp("rgl")
    return {name: write_rgl_bsdf(folder / f"{k}.bsdf", model, isotropic=True, description=name)
            for k, (name, model) in enumerate(MODELS.items())}


@pytest.fixture(scope="module")
def anisotropic(tmp_path_factory):
    folder = tmp_path_factory.mktemp("rgl-aniso")
    lobe = AnisotropicLobe(0.1, 0.5, 0.15, 0.4)
    return {
        "lobe": (lobe, write_rgl_bsdf(folder / "lobe.bsdf", lobe, isotropic=False)),
        "lobe as isotropic": (lobe, write_rgl_bsdf(folder / "lobe-iso.bsdf", lobe, isotropic=True)),
        "cook-torrance m=0.3": (MODELS["cook-torrance m=0.3"],
                                write_rgl_bsdf(folder / "ct.bsdf", MODELS["cook-torrance m=0.3"], isotropic=False)),
    }


# -- the export against its source ----------------------------------------------------------------
@pytest.mark.parametrize("name", MODELS)
def test_export_agrees_with_its_source(exports, name):
    wi, wo = random_pairs(seed=5)
    rgl = RGLBSDF.from_file(exports[name])
    error = export_error(rgl.eval(wi, wo), MODELS[name].eval(wi, wo), wi)
    assert error <= EXPORT_ERROR[name], f"{name}: {error:.4f}"


@pytest.mark.parametrize("model", [CookTorrance(0.1, 0.9, 0.1, 1.5), Lambert(0.5)], ids=["cook-torrance m=0.1", "lambert"])
def test_nodes_are_reproduced_to_float32(tmp_path, model):
    """At the pairs the writer evaluated the file gives back f_r but for the float32 rounding of
    the stored spectra (<= eps32/2; ndf and σ cancel: the writer divided by the same float32
    tables the lookup multiplies by)."""
    recorder = Recorder(model)
    path = write_rgl_bsdf(tmp_path / "m.bsdf", recorder, isotropic=True)
    wi, wo, f = recorder.calls[-1]  # the warped grids' nodes (the first call is retro-reflection)
    assert wi.shape[0] > 0.5 * ISOTROPIC_RESOLUTION.theta_i * ISOTROPIC_RESOLUTION.warp**2
    got = RGLBSDF.from_file(path).eval(wi, wo)
    np.testing.assert_allclose(got, f, rtol=EPS32, atol=0)


def test_file_holds_the_fields_the_renderers_read(exports):
    fields = read_tensor_file(exports["lambert"])
    expected = {"description": (1, "u1"), "jacobian": (1, "u1"), "ndf": (2, "<f4"), "sigma": (2, "<f4"),
                "vndf": (4, "<f4"), "luminance": (4, "<f4"), "spectra": (5, "<f4"), "wavelengths": (1, "<f4"),
                "theta_i": (1, "<f4"), "phi_i": (1, "<f4")}
    assert {k: (v.ndim, v.dtype.str.replace("|", "")) for k, v in fields.items()} == expected
    res = ISOTROPIC_RESOLUTION
    assert fields["phi_i"].tolist() == [0.0]  # one azimuth: isotropic
    assert fields["theta_i"].shape == (res.theta_i,) and np.all(np.diff(fields["theta_i"]) > 0)
    assert fields["spectra"].shape == (1, res.theta_i, 2, res.warp, res.warp)
    assert fields["luminance"].shape == (1, res.theta_i, res.warp, res.warp)
    assert fields["jacobian"].tolist() == [1]
    assert fields["wavelengths"].tolist() == [360.0, 830.0]
    np.testing.assert_array_equal(fields["spectra"][:, :, 0], fields["spectra"][:, :, 1])  # flat: photocell data
    assert bytes(fields["description"]).decode() == "lambert"
    assert np.all(fields["luminance"] >= 0) and np.all(fields["ndf"] > 0) and np.all(fields["sigma"] > 0)


# -- anisotropic ------------------------------------------------------------------------------------
#: Measured at ANISOTROPIC_RESOLUTION as above: the lobe 1.59–1.93 %, Cook–Torrance m = 0.3
#: 4.96–5.87 % (the anisotropic tables interpolate between 24 azimuths of incidence, which an
#: isotropic file never needs, at half the θi slices and a 32² grid).
ANISOTROPIC_ERROR = {"lobe": 0.025, "cook-torrance m=0.3": 0.075}


@pytest.mark.parametrize("name", ANISOTROPIC_ERROR)
def test_anisotropic_export_agrees_with_its_source(anisotropic, name):
    model, path = anisotropic[name]
    wi, wo = random_pairs(seed=6)
    error = export_error(RGLBSDF.from_file(path).eval(wi, wo), model.eval(wi, wo), wi)
    assert error <= ANISOTROPIC_ERROR[name], f"{name}: {error:.4f}"


def test_anisotropy_needs_the_anisotropic_tables(anisotropic):
    model, path = anisotropic["lobe as isotropic"]
    wi, wo = random_pairs(seed=6)
    assert export_error(RGLBSDF.from_file(path).eval(wi, wo), model.eval(wi, wo), wi) > 5 * ANISOTROPIC_ERROR["lobe"]
    fields = read_tensor_file(anisotropic["lobe"][1])
    res = ANISOTROPIC_RESOLUTION
    np.testing.assert_allclose(fields["phi_i"], np.linspace(-np.pi, np.pi, res.phi_i + 1), rtol=EPS32)
    # the closing azimuth +180° is −180° again
    np.testing.assert_array_equal(fields["spectra"][-1], fields["spectra"][0])
    assert fields["spectra"].shape == (res.phi_i + 1, res.theta_i, 2, res.warp, res.warp)
    assert not RGLBSDF.from_file(anisotropic["lobe"][1]).isotropic


# -- RGB ---------------------------------------------------------------------------------------------
#: Measured per channel (R, G, B): 0.6 %, 1.1 %, 2.4 % (×1.4 as above); blue is the channel with
#: the least diffuse light, so the specular lobe's interpolation error weighs most.
RGB_ERROR = (0.01, 0.016, 0.034)


def test_rgb_export_is_upsampled_and_projects_back(tmp_path):
    model = CookTorrance([0.6, 0.3, 0.1], [0.5, 0.5, 0.5], 0.3, 1.5)
    rgl = RGLBSDF.from_file(write_rgl_bsdf(tmp_path / "rgb.bsdf", model, isotropic=True))
    assert rgl.wavelengths.size >= 3 and not rgl.flat
    wi, wo = random_pairs(seed=7, n=3000)
    truth = model.eval(wi, wo)
    got = rgl.eval_rgb(wi, wo)
    for c in range(3):
        assert export_error(got[:, c], truth[:, c], wi) <= RGB_ERROR[c]
    # the luminance channel is the ȳ-weighted mean of the spectrum
    spectra = rgl.eval_spectral(wi[:50], wo[:50], rgl.wavelengths)
    np.testing.assert_allclose(rgl.eval(wi[:50], wo[:50]), spectra @ luminance_weights(rgl.wavelengths), rtol=1e-6)


def test_grey_rgb_is_exported_as_the_one_channel_case(tmp_path):
    grey = write_rgl_bsdf(tmp_path / "grey.bsdf", Lambert([0.5, 0.5, 0.5]), isotropic=True)
    one = write_rgl_bsdf(tmp_path / "one.bsdf", Lambert(0.5), isotropic=True)
    a, b = RGLBSDF.from_file(grey), RGLBSDF.from_file(one)
    assert a.flat and a.wavelengths.size == RGBUpsampling(a.wavelengths).wavelengths.size
    wi, wo = random_pairs(seed=8, n=2000)
    # the same tables but for the upsampling's rounding (the bands sum to 1 to 1e-16) and float32
    np.testing.assert_allclose(a.eval(wi, wo), b.eval(wi, wo), rtol=2 * EPS32)


# -- holes and retro-reflection ----------------------------------------------------------------------
class WithHoles:
    """NaN at pairs with both zeniths beyond ``zenith_deg`` (as a reconstruction without data there)."""

    def __init__(self, brdf, zenith_deg):
        self.brdf, self.cos = brdf, np.cos(np.radians(zenith_deg))

    def eval(self, wi, wo):
        f = self.brdf.eval(wi, wo)
        return np.where((np.asarray(wi)[..., 2] < self.cos) & (np.asarray(wo)[..., 2] < self.cos), np.nan, f)


def test_holes_are_an_error_unless_filled(tmp_path):
    model = MODELS["cook-torrance m=0.3"]
    with pytest.raises(ValueError, match=r"holes\.bsdf: brdf\.eval returned \d+ non-finite value\(s\) above the horizon"):
        write_rgl_bsdf(tmp_path / "holes.bsdf", WithHoles(model, 82.0), isotropic=True)
    assert list(tmp_path.iterdir()) == []  # nothing written half-way
    path = write_rgl_bsdf(tmp_path / "holes.bsdf", WithHoles(model, 82.0), isotropic=True, missing="nearest")
    wi, wo = random_pairs(seed=5)
    # below 80° the fill only enters through the interpolation next to 82°: within the plain bar
    assert export_error(RGLBSDF.from_file(path).eval(wi, wo), model.eval(wi, wo), wi) <= EXPORT_ERROR["cook-torrance m=0.3"]


class WithoutRetroReflection:
    """NaN where ωi = ωo exactly at and beyond ``zenith_deg`` (a goniometer's detector cannot sit on its lamp)."""

    def __init__(self, brdf, zenith_deg):
        self.brdf, self.cos = brdf, np.cos(np.radians(zenith_deg))

    def eval(self, wi, wo):
        wi, wo = np.broadcast_arrays(np.asarray(wi), np.asarray(wo))
        retro = np.all(wi == wo, axis=-1) & (wi[..., 2] <= self.cos)
        return np.where(retro, np.nan, self.brdf.eval(wi, wo))


def test_retro_reflection_without_data_is_filled_from_its_neighbours(tmp_path):
    model = MODELS["cook-torrance m=0.3"]
    path = write_rgl_bsdf(tmp_path / "r.bsdf", WithoutRetroReflection(model, 30.0), isotropic=True)
    wi, wo = random_pairs(seed=5)
    assert export_error(RGLBSDF.from_file(path).eval(wi, wo), model.eval(wi, wo), wi) <= EXPORT_ERROR["cook-torrance m=0.3"]
    with pytest.raises(ValueError, match="no finite retro-reflection value"):
        write_rgl_bsdf(tmp_path / "none.bsdf", WithoutRetroReflection(model, 0.0), isotropic=True)


def test_scattered_reconstruction_is_exported(tmp_path):
    """The processing path: a ScatteredBRDF (from samples of a Cook–Torrance) of arms that
    reach 85° has no value beyond — an error by default — and is exported with missing="nearest"."""
    rng = np.random.default_rng(4)
    n, top = 4000, np.cos(np.radians(85.0))
    angles = [np.degrees(np.arccos(rng.uniform(top, 1, n))), rng.uniform(-180, 180, n)]
    angles_o = [np.degrees(np.arccos(rng.uniform(top, 1, n))), rng.uniform(-180, 180, n)]
    model = MODELS["cook-torrance m=0.5"]
    f = model.eval(spherical_to_vector(*np.radians(angles)), spherical_to_vector(*np.radians(angles_o)))
    rec = ScatteredBRDF.from_samples(angles[1], angles[0], angles_o[1], angles_o[0], f, isotropic=True,
                                     reciprocal=True, neighbours=25, max_zenith_deg=85.0)
    with pytest.raises(ValueError, match="non-finite value"):
        write_rgl_bsdf(tmp_path / "s.bsdf", rec, isotropic=True)
    path = write_rgl_bsdf(tmp_path / "s.bsdf", rec, isotropic=True, missing="nearest")
    wi, wo = random_pairs(seed=9, n=2000)
    truth = rec.eval(wi, wo)
    ok = np.isfinite(truth)
    assert ok.mean() > 0.99
    # Measured 2.4 % here, 8.3 % and 7.8 % with seeds 5 and 6: the reconstruction's own spikes
    # at θh = 0 towards grazing (×3 the Cook–Torrance peak at θi = 70°), narrower than a cell
    # of the warped grid, dominate; the bar is the largest × 1.4. (The slices beyond 85° have
    # no value at all and take the 85° slice's.)
    assert export_error(RGLBSDF.from_file(path).eval(wi, wo)[ok], truth[ok], wi[ok]) <= 0.12


# -- conventions and bad input -----------------------------------------------------------------------
def test_eval_follows_the_brdf_conventions(exports):
    rgl = RGLBSDF.from_file(exports["lambert"])
    up, down = np.array([0.0, 0.6, 0.8]), np.array([0.0, 0.6, -0.8])
    assert rgl.eval(up, down) == 0.0 and rgl.eval(down, up) == 0.0
    assert np.isnan(rgl.eval(np.array([np.nan, 0, 1.0]), up))
    assert rgl.eval(up.astype(np.float32), up.astype(np.float32)).dtype == np.float32
    assert rgl.description == "lambert" and rgl.flat and rgl.isotropic and rgl.jacobian
    with pytest.raises(ValueError, match="not unit length"):
        rgl.eval(2 * up, up)


class WrongShape:
    def eval(self, wi, wo):
        return np.ones(np.broadcast_shapes(np.shape(wi), np.shape(wo))[:-1] + (2,))


@pytest.mark.parametrize("kwargs, brdf, error, match", [
    ({}, WrongShape(), ValueError, r"bad\.bsdf: brdf\.eval returns values of shape \(2,\)"),
    ({}, object(), ValueError, r"bad\.bsdf: .* has no eval"),
    ({"rgb": True}, Lambert(0.5), ValueError, r"bad\.bsdf: rgb=True but brdf\.eval returns one channel"),
    ({"wavelengths": [500.0, 400.0]}, Lambert(0.5), ValueError, r"bad\.bsdf: wavelengths: expected .* increasing"),
    ({"wavelengths": [400.0, 500.0]}, Lambert([0.5, 0.5, 0.5]), ValueError, "at least 3 wavelengths"),
    ({"missing": "zero"}, Lambert(0.5), ValueError, r"missing must be 'raise' or 'nearest'"),
    ({"resolution": 32}, Lambert(0.5), ValueError, "resolution must be an RGLResolution"),
])
def test_bad_input_is_one_line_and_writes_nothing(tmp_path, kwargs, brdf, error, match):
    with pytest.raises(error, match=match) as info:
        write_rgl_bsdf(tmp_path / "bad.bsdf", brdf, isotropic=True, **kwargs)
    assert "\n" not in str(info.value)
    assert list(tmp_path.iterdir()) == []


def test_existing_file_and_bad_resolution(tmp_path, exports):
    with pytest.raises(FileExistsError, match="exists"):
        write_rgl_bsdf(exports["lambert"], Lambert(0.5), isotropic=True)
    for bad in ({"warp": 1}, {"theta_i": 0}, {"phi_i": 2}, {"theta_i_max_deg": 90.0}, {"ndf": 2.5}):
        with pytest.raises(ValueError, match="RGLResolution: "):
            RGLResolution(**bad)


def test_files_that_are_not_rgl_files_are_named(tmp_path, exports):
    junk = tmp_path / "junk.bsdf"
    junk.write_bytes(b"not a tensor file at all")
    with pytest.raises(TensorFileError, match=r"junk\.bsdf: not a tensor file"):
        RGLBSDF.from_file(junk)
    fields = read_tensor_file(exports["lambert"])
    whole = exports["lambert"].read_bytes()
    cut = tmp_path / "cut.bsdf"
    cut.write_bytes(whole[: len(whole) // 2])
    with pytest.raises(TensorFileError, match=r"cut\.bsdf: field '.*' .* lies outside the file"):
        RGLBSDF.from_file(cut)
    cases = {
        "missing": ({k: v for k, v in fields.items() if k != "vndf"}, r"field 'vndf' is missing"),
        "dtype": ({**fields, "ndf": fields["ndf"].astype(np.float64)}, r"field 'ndf' has shape .* dtype float64"),
        "shape": ({**fields, "spectra": fields["spectra"][:, :-1]}, r"field 'spectra' has shape .* does not fit"),
        "order": ({**fields, "theta_i": fields["theta_i"][::-1].copy()}, r"field 'theta_i' must hold .* increasing"),
    }
    for name, (bad, match) in cases.items():
        path = write_tensor_file(tmp_path / f"{name}.bsdf", bad)
        with pytest.raises(ValueError, match=rf"{name}\.bsdf: .*{match}"):
            RGLBSDF.from_file(path)


# -- Mitsuba 3 reads the file as RGLBSDF does --------------------------------------------------------
@pytest.fixture(scope="module")
def mi():
    mitsuba = pytest.importorskip("mitsuba")
    mitsuba.set_variant("scalar_spectral")
    return mitsuba


def mitsuba_eval(mi, path, wi, wo, wavelengths=None):
    """Mitsuba's BSDF.eval (f_r cos θo, Mitsuba's si.wi = our ωi) at each pair: (n,) or (n, 4)."""
    bsdf = mi.load_dict({"type": "measured", "filename": str(path)})
    ctx, si = mi.BSDFContext(), mi.SurfaceInteraction3f()
    if wavelengths is not None:
        si.wavelengths = mi.Spectrum(*wavelengths)
    out = np.empty((wi.shape[0], 4))
    for k in range(wi.shape[0]):
        si.wi = mi.Vector3f(*wi[k])
        out[k] = np.array(bsdf.eval(ctx, si, mi.Vector3f(*wo[k])))
    return out if wavelengths is not None else out[:, 0]


#: Mitsuba evaluates in float32: the angles, the warp's inversion (a dozen table lookups and
#: a quadratic) and the bilinear reads each round by ~eps32, and a rounding in the warped
#: coordinates is amplified by the spectra's slope across a cell. 1000 eps32 (1.2e-4) bounds
#: that with room; measured: at most 2.4e-5 (200 eps32), median 2 eps32. A misread table, an
#: axis swapped or a wrong interpolation shows as errors of 1e-3 and more.
MITSUBA_RTOL = 1000 * EPS32


@pytest.mark.parametrize("case", ["cook-torrance m=0.3", "lambert", "anisotropic lobe"])
def test_mitsuba_reads_the_file_as_rglbsdf_does(mi, exports, anisotropic, case):
    if case == "anisotropic lobe":
        (model, path), bar = anisotropic["lobe"], ANISOTROPIC_ERROR["lobe"]
    else:
        model, path, bar = MODELS[case], exports[case], EXPORT_ERROR[case]
    wi, wo = random_pairs(seed=10)
    theirs = mitsuba_eval(mi, path, wi, wo)
    ours = RGLBSDF.from_file(path).eval(wi, wo) * wo[:, 2]
    np.testing.assert_allclose(theirs, ours, rtol=MITSUBA_RTOL, atol=MITSUBA_RTOL * 1e-6 * np.max(ours))
    # and so the renderer's error against the source is the export's
    assert export_error(theirs / wo[:, 2], model.eval(wi, wo), wi) <= bar


def test_mitsuba_reads_files_we_do_not_write_as_rglbsdf_does(mi, anisotropic, tmp_path):
    """Two variants of the format the database has and our writer does not make: spectra
    without the Jacobian (``jacobian`` 0), and an anisotropic file holding half the azimuths
    of incidence (φi over [−180°, 0°]: Mitsuba's "reduction" 2, ωi mirrored into it)."""
    lobe, path = anisotropic["lobe"]
    fields = read_tensor_file(path)
    half = fields["phi_i"].size // 2 + 1  # −180° … 0°
    assert fields["phi_i"][half - 1] == 0.0
    variants = {
        "no-jacobian": {**fields, "jacobian": np.array([0], dtype=np.uint8)},
        "half-azimuths": {**fields, "phi_i": fields["phi_i"][:half], "vndf": fields["vndf"][:half],
                          "spectra": fields["spectra"][:half], "luminance": fields["luminance"][:half]},
    }
    wi, wo = random_pairs(seed=12)
    for name, variant in variants.items():
        file = write_tensor_file(tmp_path / f"{name}.bsdf", variant)
        rgl = RGLBSDF.from_file(file)
        ours = rgl.eval(wi, wo) * wo[:, 2]
        np.testing.assert_allclose(mitsuba_eval(mi, file, wi, wo), ours, rtol=MITSUBA_RTOL,
                                   atol=MITSUBA_RTOL * 1e-6 * np.max(ours), err_msg=name)
    assert rgl.reduction == 2
    # the lobe is symmetric under y -> −y and x -> −x: half the azimuths hold all of it
    assert export_error(rgl.eval(wi, wo), lobe.eval(wi, wo), wi) <= ANISOTROPIC_ERROR["lobe"]


def test_mitsuba_reads_an_rgb_export_spectrally(mi, tmp_path):
    path = write_rgl_bsdf(tmp_path / "rgb.bsdf", CookTorrance([0.6, 0.3, 0.1], [0.5, 0.5, 0.5], 0.3, 1.5), isotropic=True)
    wi, wo = random_pairs(seed=11, n=2000)
    lam = (415.0, 505.0, 590.0, 700.0)
    theirs = mitsuba_eval(mi, path, wi, wo, wavelengths=lam)
    ours = RGLBSDF.from_file(path).eval_spectral(wi, wo, lam) * wo[:, 2:3]
    np.testing.assert_allclose(theirs, ours, rtol=MITSUBA_RTOL, atol=MITSUBA_RTOL * 1e-6 * np.max(ours))


VIEW_DEG = 30.0


def render_mean(mi, bsdf, spp=16):
    """Mean and its standard error of a 32 × 32 image of a large plane under a constant emitter
    of radiance 1 (direct light only), seen by an orthographic camera at VIEW_DEG from the
    normal: each pixel estimates L = ∫ f_r cos θo dωo at ωi = the view direction."""
    t = np.radians(VIEW_DEG)
    eye = [5 * np.sin(t), 0.0, 5 * np.cos(t)]
    scene = mi.load_dict({
        "type": "scene",
        "integrator": {"type": "path", "max_depth": 2},
        "sensor": {"type": "orthographic",
                   "to_world": mi.ScalarTransform4f().look_at(origin=eye, target=[0, 0, 0], up=[0, 0, 1])
                   @ mi.ScalarTransform4f().scale([0.5, 0.5, 1]),
                   "film": {"type": "hdrfilm", "width": 32, "height": 32, "pixel_format": "luminance",
                            "rfilter": {"type": "box"}},
                   "sampler": {"type": "independent", "sample_count": spp}},
        "emitter": {"type": "constant", "radiance": {"type": "uniform", "value": 1.0}},
        "plane": {"type": "rectangle", "bsdf": bsdf, "to_world": mi.ScalarTransform4f().scale([10, 10, 1])},
    })
    image = np.array(mi.render(scene, seed=1), dtype=float)[..., 0]
    assert np.all(np.isfinite(image)) and np.all(image > 0)  # every pixel sees the lit plane
    return image.mean(), image.std(ddof=1) / np.sqrt(image.size)


def test_rendered_export_matches_our_prediction_and_mitsubas_own_diffuse(mi, exports):
    """Pixels are independent Monte Carlo estimates: the image mean is within 5 standard errors
    of its expectation (a fixed seed: the same numbers every run). Expectations: our RGLBSDF's
    directional albedo (the renderer reading our file as we do), and — for Lambert ρ = 0.6 —
    Mitsuba's own ``diffuse`` rendered alike, whose expectation is ρ."""
    view = np.array([np.sin(np.radians(VIEW_DEG)), 0.0, np.cos(np.radians(VIEW_DEG))])
    for name in ("lambert", "cook-torrance m=0.3"):
        mean, se = render_mean(mi, {"type": "measured", "filename": str(exports[name])})
        predicted = float(directional_albedo(RGLBSDF.from_file(exports[name]), view))
        assert abs(mean - predicted) <= 5 * se, f"{name}: {mean} vs {predicted} ± {se}"
        truth = float(directional_albedo(MODELS[name], view))
        assert abs(predicted - truth) <= EXPORT_ERROR[name] * truth  # the export's albedo error
    mean, se = render_mean(mi, {"type": "diffuse", "reflectance": {"type": "uniform", "value": 0.6}})
    assert abs(mean - 0.6) <= 5 * se


def test_an_anisotropic_ndf_estimate_without_its_v_nodes_is_one_line():
    from processing.rgl_bsdf import estimate_ndf

    u = np.linspace(0.0, 1.0, 5)
    with pytest.raises(ValueError, match=r"^estimate_ndf: an anisotropic \(Nv, Nu\) retro-reflection table needs its v"):
        estimate_ndf(np.ones((4, 5)), u)
