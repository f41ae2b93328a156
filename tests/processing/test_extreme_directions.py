"""Every model and variant at the edges of the hemisphere: the full (ωi class × ωo class) matrix.

Direction classes: the normal, a hair above the horizon (cos θ = 1e-12, 1e-300 and the
smallest subnormal), exactly on the horizon (z = 0), below it, straight down, and NaN
components. Conventions checked (processing/models.py): a finite f_r >= the model's diffuse
floor strictly above the horizon (never inf), exactly 0 — silently — at or below it, and NaN
out for NaN in (documented propagation: ``as_directions`` passes NaN through), for float64
and float32 input (float32 in, float32 out) and per-channel (RGB) parameters. Warnings are
errors in this suite, and numpy floating-point errors raise here (underflow to 0 excepted).
"""

import numpy as np
import pytest

from processing.albedo import directional_albedo
from processing.fresnel import MAX_INDEX, fresnel_conductor, fresnel_dielectric, fresnel_schlick
from processing.geometry import COS_ULPS, as_cosines
from processing.microfacet import MIN_ROUGHNESS, beckmann, g_smith_beckmann, g_vcavity, gaussian, smith_g1_from
from processing.models import CookTorrance, Lambert, ModifiedPhong, Phong


@pytest.fixture(autouse=True)
def numpy_raises():
    with np.errstate(all="raise", under="ignore"):  # underflow to 0 is the right answer for e^-huge
        yield


# --- the models: every class, every option, RGB parameters --------------------------------------

COPPER = [0.27 + 3.6j, 0.68 + 2.6j, 1.2 + 2.3j]


def _zoo():
    zoo = {  # name: (model, diffuse floor of f_r above the horizon, per channel)
        "lambert": (Lambert(0.6), 0.6 / np.pi),
        "lambert-black": (Lambert(0.0), 0.0),
        "lambert-rgb": (Lambert([0.2, 0.5, 0.9]), np.array([0.2, 0.5, 0.9]) / np.pi),
        "phong": (Phong(0.1, 0.3, 20.0), 0.1),
        "phong-n0": (Phong(0.1, 0.3, 0.0), 0.1),
        "phong-n1e6": (Phong(0.0, 1.0, 1e6), 0.0),
        "phong-rgb": (Phong([0.1, 0.2, 0.3], [0.5, 0.4, 0.3], [10.0, 100.0, 1000.0]), np.array([0.1, 0.2, 0.3])),
        "modified-phong": (ModifiedPhong(0.3, 0.6, 50.0), 0.3 / np.pi),
        "modified-phong-n0": (ModifiedPhong(0.3, 0.6, 0.0), 0.3 / np.pi),
        "modified-phong-n1e6": (ModifiedPhong(0.0, 1.0, 1e6), 0.0),
        "modified-phong-rgb": (ModifiedPhong([0.1, 0.2, 0.3], [0.5, 0.4, 0.3], 200.0), np.array([0.1, 0.2, 0.3]) / np.pi),
    }
    for d in CookTorrance.DISTRIBUTIONS:
        for fr in CookTorrance.FRESNELS:
            for g in CookTorrance.GEOMETRIES:
                iors = {"": 0.2 + 3j} if fr == "conductor" else {"": 1.5, "-tir": 1 / 1.5}  # ior < 1: TIR
                for tag, ior in iors.items():
                    zoo[f"ct-{d}-{fr}-{g}{tag}"] = (CookTorrance(0.1, 0.7, 0.2, ior, distribution=d, fresnel=fr, geometry=g), 0.1 / np.pi)
    for g in CookTorrance.GEOMETRIES:
        zoo[f"ct-beckmann-exact-{g}-ior1"] = (CookTorrance(0.1, 0.7, 0.2, 1.0, geometry=g), 0.1 / np.pi)  # reflects nothing
        for m in (MIN_ROUGHNESS, 1e3):
            zoo[f"ct-beckmann-exact-{g}-m{m:g}"] = (CookTorrance(0.0, 1.0, m, 1.5, geometry=g), 0.0)
        zoo[f"ct-gaussian-exact-{g}-m{MIN_ROUGHNESS:g}"] = (
            CookTorrance(0.0, 1.0, MIN_ROUGHNESS, 1.5, distribution="gaussian", geometry=g), 0.0)
        zoo[f"ct-copper-rgb-{g}"] = (CookTorrance(0.0, 1.0, 0.2, COPPER, fresnel="conductor", geometry=g), 0.0)
    zoo["ct-dielectric-rgb-smith"] = (
        CookTorrance([0.1, 0.3, 0.5], 0.6, [0.05, 0.2, 0.8], [1.3, 1.5, 1 / 1.5], geometry="smith"), np.array([0.1, 0.3, 0.5]) / np.pi)
    zoo["ct-gaussian-schlick-rgb-v-cavity"] = (
        CookTorrance([0.1, 0.3, 0.5], 0.6, [0.05, 0.2, 0.8], [1.3, 1.5, 1 / 1.5], distribution="gaussian", fresnel="schlick"),
        np.array([0.1, 0.3, 0.5]) / np.pi)
    return zoo


ZOO = _zoo()

# --- the direction classes -----------------------------------------------------------------------

PHI = 0.3  # ωi's azimuth (ωo gets several, see _partners)


def _at(z, phi=PHI):
    r = np.sqrt((1.0 - z) * (1.0 + z))
    return np.array([r * np.cos(phi), r * np.sin(phi), z])


DIRECTIONS = {  # name: (vector, "above" | "off" (at or below the horizon) | "nan")
    "normal": (np.array([0.0, 0.0, 1.0]), "above"),
    "oblique": (_at(0.5), "above"),
    "grazing-1e-12": (_at(1e-12), "above"),
    "grazing-1e-300": (_at(1e-300), "above"),
    "grazing-subnormal": (_at(5e-324), "above"),
    "horizon": (_at(0.0), "off"),
    "below": (_at(-0.8), "off"),
    "below-grazing": (_at(-1e-300), "off"),
    "straight-down": (np.array([0.0, 0.0, -1.0]), "off"),
    "nan": (np.array([np.nan, np.nan, np.nan]), "nan"),
    "nan-x": (np.array([np.nan, 0.0, 1.0]), "nan"),
    "nan-z": (np.array([0.0, 0.0, np.nan]), "nan"),
}


def _partners(w):
    """ωo of the same class at four azimuths relative to ωi: the same (ωo = ωi), the exact
    mirror (−x, −y, z: the specular configuration, ωi + ωo vertical), perpendicular, and a
    generic one (2 rad away, inexact)."""
    x, y, z = w
    rot = np.array([np.cos(2.0), np.sin(2.0)])
    generic = np.array([rot[0] * x - rot[1] * y, rot[1] * x + rot[0] * y, z])
    return np.stack([w, np.array([-x, -y, z]), np.array([-y, x, z]), generic])


def _kind(name, dtype):
    """The class of a direction as the model sees it: 1e-300 is 0 in float32."""
    v, kind = DIRECTIONS[name]
    if kind == "above" and not v.astype(dtype)[2] > 0:
        return "off"
    return kind


def _check(f, kind_i, kind_o, floor, dtype, shape):
    assert f.dtype == dtype and f.shape == shape
    if "nan" in (kind_i, kind_o):  # NaN in either direction: NaN out, in every channel
        assert np.all(np.isnan(f)), f
    elif kind_i == "above" and kind_o == "above":
        assert np.all(np.isfinite(f)), f
        assert np.all(f >= np.asarray(floor, dtype) * (1 - 1e-6)), (f, floor)
    else:  # at or below the horizon: exactly (+)0
        assert np.all(f == 0) and not np.any(np.signbit(f)), f


@pytest.mark.parametrize("dtype", [np.float64, np.float32], ids=["f64", "f32"])
@pytest.mark.parametrize("wo_name", DIRECTIONS)
@pytest.mark.parametrize("wi_name", DIRECTIONS)
@pytest.mark.parametrize("model_name", ZOO)
def test_every_model_at_every_direction_pair(model_name, wi_name, wo_name, dtype):
    model, floor = ZOO[model_name]
    wi = DIRECTIONS[wi_name][0].astype(dtype)
    wo = _partners(DIRECTIONS[wo_name][0]).astype(dtype)
    ki, ko = _kind(wi_name, dtype), _kind(wo_name, dtype)
    chan = () if model.channels is None else (model.channels,)
    _check(model.eval(wi, wo), ki, ko, floor, dtype, (4,) + chan)  # one ωi against four ωo
    _check(model.eval(wo, wi), ko, ki, floor, dtype, (4,) + chan)  # the roles swapped
    _check(model.eval(wi, wo[1]), ki, ko, floor, dtype, chan)  # single vectors: the mirror pair


# --- the reported bug, at its cause ---------------------------------------------------------------

DOWN = np.array([0.0, 0.0, -1.0])
UP = np.array([0.0, 0.0, 1.0])


@pytest.mark.parametrize("m", [MIN_ROUGHNESS, 0.2, 1e3])
def test_smith_g1_straight_down_is_zero_without_a_division_by_zero(m):
    # cos = −1, sin = 0 used to give a = −1/0 (the "small" branch taken for cos < 0 = m sin·30)
    assert smith_g1_from(-1.0, 0.0, m) == 0.0
    assert smith_g1_from(np.array([-1.0, 0.0, -0.8, -1e-300]), np.array([0.0, 1.0, 0.6, 1.0]), m).tolist() == [0.0] * 4
    assert g_smith_beckmann(DOWN, UP, m) == 0.0 and g_smith_beckmann(UP, DOWN, m) == 0.0
    assert CookTorrance(0.2, 0.5, m, 1.5, geometry="smith").eval(DOWN, UP) == 0.0


def test_smith_g1_a_hair_above_the_horizon_is_small_and_finite():
    # a = cos/(m sin) underflows towards 0; the old 1/a form overflowed to inf (then G1 = 0 by luck)
    cos = np.array([1e-12, 1e-300, 1e-310, 5e-324])
    g = smith_g1_from(cos, np.ones_like(cos), 1e3)
    assert np.all(np.isfinite(g)) and np.all(g >= 0) and np.all(g < 1e-14)
    assert g[0] == pytest.approx(2 * np.sqrt(np.pi) * 1e-15, rel=1e-6)  # G1 ≈ 2√π a for a → 0
    assert smith_g1_from(1.0, 0.0, 0.5) == 1.0  # normal incidence: a = ∞, G1 = 1


def test_microfacet_helpers_propagate_nan():
    assert np.isnan(smith_g1_from(np.nan, 0.0, 0.2)) and np.isnan(smith_g1_from(0.5, np.nan, 0.2))
    assert np.isnan(beckmann(np.nan, 0.2)) and np.isnan(gaussian(np.nan, 0.2))
    assert np.isnan(g_vcavity(UP, np.array([0.0, 0.0, np.nan]), UP))


def test_vcavity_at_the_grazing_mirror_pair_does_not_overflow():
    eps = 5e-324  # ωo·h = 5e-324: 2(n·h)/(ωo·h) overflowed before the quotient was formed
    wi, wo = np.array([1.0, 0.0, eps]), np.array([-1.0, 0.0, eps])
    assert g_vcavity(wi, wo, UP) == 1.0


@pytest.mark.parametrize("fresnel", ["exact", "schlick"])
@pytest.mark.parametrize("ior", [1e-300, 1e-12, 1 / 1.5, 1.0, 1.5, MAX_INDEX])
def test_fresnel_at_grazing_cosines_and_extreme_indices(fresnel, ior):
    fn = fresnel_dielectric if fresnel == "exact" else fresnel_schlick
    c = np.array([0.0, 5e-324, 1e-300, 1e-12, 0.5, 1.0 - 1e-16, 1.0])
    f = fn(c, ior)  # TIR at a tiny cosine used to overflow (n² − 1)/c²; n² underflowed in Schlick
    assert np.all((f >= 0) & (f <= 1))
    if ior < 1:
        assert np.all(f[:4] == 1.0)  # beyond the critical angle


@pytest.mark.parametrize("eta", [1e-300, 0.2, 1.0, 3.0, MAX_INDEX])
@pytest.mark.parametrize("k", [0.0, 1e-300, 3.0, MAX_INDEX])
def test_conductor_at_grazing_cosines_and_extreme_indices(eta, k):
    f = fresnel_conductor(np.array([0.0, 5e-324, 1e-300, 1e-12, 0.5, 1.0]), eta, k)
    assert np.all((f >= 0) & (f <= 1))


def test_indices_beyond_max_index_are_rejected():
    with pytest.raises(ValueError, match="ior must be > 0 and <= 1e"):
        fresnel_dielectric(0.5, 1e11)
    with pytest.raises(ValueError, match="k must be >= 0 and <= 1e"):
        fresnel_conductor(0.5, 1.0, 1e11)
    with pytest.raises(ValueError, match=r"CookTorrance: ior must be finite and > 0 and <= 1e\+10"):
        CookTorrance(0.1, 0.5, 0.2, 1e11)
    with pytest.raises(ValueError, match=r"imaginary part k\) must be finite and >= 0 and <= 1e\+10"):
        CookTorrance(0.1, 0.5, 0.2, 0.2 + 1e11j, fresnel="conductor")


# --- directional albedo at the same incidence classes ---------------------------------------------

ALBEDO_MODELS = [name for name in ZOO if not name.endswith("-ior1")]


def _within_energy_bound(model):
    """Whether the model claims albedo <= 1 for these parameters: energy conserving, with
    kd + ks <= 1, and a roughness inside the range the quadrature is validated on (1e-4 … 1;
    at MIN_ROUGHNESS and grazing incidence the 2e-7 rad lobe is under-resolved, ~1e-1)."""
    p = model._params
    budget = p["albedo"] if "albedo" in p else p["kd"] + p["ks"]
    m = p.get("roughness", 0.1)
    return model.energy_conserving and np.all(budget <= 1) and np.all((m >= 1e-4) & (m <= 1))


@pytest.mark.parametrize("dtype", [np.float64, np.float32], ids=["f64", "f32"])
@pytest.mark.parametrize("wi_name", DIRECTIONS)
@pytest.mark.parametrize("model_name", ALBEDO_MODELS)
def test_directional_albedo_at_every_incidence_class(model_name, wi_name, dtype):
    model, _ = ZOO[model_name]
    wi = DIRECTIONS[wi_name][0].astype(dtype)
    a = directional_albedo(model, wi)
    assert a.dtype == np.float64 and a.shape == (() if model.channels is None else (model.channels,))
    kind = _kind(wi_name, dtype)
    if kind == "nan":
        assert np.all(np.isnan(a))
    elif kind == "off":
        assert np.all(a == 0) and not np.any(np.signbit(a))
    else:
        assert np.all(np.isfinite(a)) and np.all(a >= 0)
        if _within_energy_bound(model):
            assert np.all(a <= 1 + 1e-6)


def test_directional_albedo_of_a_batch_mixing_every_class():
    names = list(DIRECTIONS)
    wi = np.stack([DIRECTIONS[n][0] for n in names]).reshape(3, 4, 3)
    a = directional_albedo(ZOO["ct-copper-rgb-smith"][0], wi).reshape(len(names), 3)
    for name, row in zip(names, a):
        kind = _kind(name, np.float64)
        assert (np.all(np.isnan(row)) if kind == "nan" else np.all(row == 0) if kind == "off" else np.all(row > 0)), (name, row)


def test_directional_albedo_rejects_non_unit_directions():
    with pytest.raises(ValueError, match=r"directional_albedo wi: 1 vector\(s\) are not unit length"):
        directional_albedo(ZOO["lambert"][0], np.array([0.0, 0.0, 2.0]))


# --- cosines: rounding is clamped, anything larger is an error -------------------------------------


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_as_cosines_clamps_rounding_only(dtype):
    eps = np.finfo(dtype).eps
    one = dtype(1)
    c = np.array([one + 2 * eps, -one - 2 * eps, one + COS_ULPS * eps, 0.5, np.nan], dtype=dtype)
    out = as_cosines(c)
    assert out.dtype == dtype
    assert out[0] == 1 and out[1] == -1 and out[2] == 1 and out[3] == dtype(0.5) and np.isnan(out[4])
    assert as_cosines(-2 * eps, lo=0.0) == 0.0
    with pytest.raises(ValueError, match=r"ray cosine: 1 value\(s\) lie outside \[-1, 1\] by more than rounding"):
        as_cosines(np.array([0.5, 1.01], dtype=dtype), "ray cosine")
    with pytest.raises(ValueError, match="outside"):
        as_cosines(np.array([one + 8 * eps], dtype=dtype))  # beyond the allowance of COS_ULPS = 4
    with pytest.raises(ValueError, match=r"outside \[0, 1\]"):
        as_cosines(np.array([-0.01], dtype=dtype), lo=0.0)


def test_as_cosines_allowance_follows_the_dtype():
    assert as_cosines(np.float32(1) + np.finfo(np.float32).eps) == 1  # a float32 rounding
    with pytest.raises(ValueError, match="1.0000001"):
        as_cosines(1.0 + float(np.finfo(np.float32).eps))  # ... is not a float64 rounding
    with pytest.raises(ValueError, match="index"):
        as_cosines([[0.0, 1.0], [1.5, 0.0]])  # integer / nested input: float64, position reported


@pytest.mark.parametrize(
    "fn, name",
    [
        (lambda c: beckmann(c, 0.2), "beckmann: cos_theta_h"),
        (lambda c: gaussian(c, 0.2), "gaussian: cos_theta_h"),
        (lambda c: fresnel_dielectric(c, 1.5), "fresnel: cos_theta"),
        (lambda c: fresnel_schlick(c, 1.5), "fresnel: cos_theta"),
        (lambda c: fresnel_conductor(c, 0.2, 3.0), "fresnel: cos_theta"),
    ],
    ids=["beckmann", "gaussian", "fresnel-exact", "fresnel-schlick", "fresnel-conductor"],
)
def test_functions_of_a_cosine_clamp_rounding_and_reject_the_rest(fn, name):
    eps = np.finfo(float).eps
    assert fn(1.0 + 2 * eps) == fn(1.0)  # a rounding-sized excursion is clamped to 1
    with pytest.raises(ValueError, match=name + r": 1 value\(s\) lie outside"):
        fn(1.01)
    with pytest.raises(ValueError, match=name):
        fn(1.0 + 1e-9)  # the old fresnel tolerance (1e-6) let this one through silently
