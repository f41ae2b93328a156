"""Every model and variant at the edges of the hemisphere: the full (ωi class × ωo class) matrix.

Direction classes: the normal, a hair above the horizon (cos θ = 1e-12, 1e-300 and the
smallest subnormal), exactly on the horizon (z = 0), below it, straight down, and NaN
components. Conventions checked (processing/models.py): a finite f_r >= the model's diffuse
floor strictly above the horizon (never inf), exactly 0 — silently — at or below it, and NaN
out for NaN in (documented propagation: ``as_directions`` passes NaN through), for float64
and float32 input (float32 in, float32 out) and per-channel (RGB) parameters. Warnings are
errors in this suite, and numpy floating-point errors raise here (underflow to 0 excepted).
Each matrix is a few tests that evaluate all its cases in broadcast calls and, failing,
list every failing case (tests/numerics.py ``assert_no_failing_cases``), not the first.
"""

import numpy as np
import pytest

from processing.albedo import directional_albedo
from processing.fresnel import MAX_INDEX, fresnel_conductor, fresnel_dielectric, fresnel_schlick
from processing.geometry import COS_ULPS, as_cosines
from processing.microfacet import MIN_ROUGHNESS, beckmann, g_smith_beckmann, g_vcavity, gaussian, smith_g1_from
from processing.models import CookTorrance, Lambert, ModifiedPhong, Phong

from ..numerics import assert_no_failing_cases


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


# --- every model at every direction pair: every case in a few vectorized calls ------------------
# A case is (model, ωi class, ωo class, dtype), checked in three forms: f(ωi → ωo) and the roles
# swapped, over the four partners of the ωo class, and a single-vector call at the mirror pair.
# The first two are one broadcast call per model (every class pair at once); the single-vector
# call stays one call per pair (its 0-d path is its own). A failure lists every failing case.

NAMES = list(DIRECTIONS)
PARTNERS = ("same", "mirror", "perpendicular", "generic")  # the order of _partners
MIRROR = PARTNERS.index("mirror")
CLASS_VECTORS = np.stack([DIRECTIONS[name][0] for name in NAMES])  # (12, 3): ωi of each class
PARTNER_VECTORS = np.stack([_partners(DIRECTIONS[name][0]) for name in NAMES])  # (12, 4, 3)
PAIRS = (len(NAMES), len(NAMES))


def _evaluate(fn, *args):
    """fn(*args), or the exception it raised (numpy floating-point errors raise in this module)."""
    try:
        return fn(*args)
    except Exception as e:  # every failure is reported with its case, not the first one alone
        return e


def _pair_kinds(dtype):
    """(12, 12) what f_r must be at each (ωi class, ωo class): "nan" if either is NaN, "above"
    if both are strictly above the horizon in ``dtype``, else "off"."""
    kind = np.array([_kind(name, dtype) for name in NAMES])
    ki, ko = kind[:, None], kind[None, :]
    return np.where((ki == "nan") | (ko == "nan"), "nan", np.where((ki == "above") & (ko == "above"), "above", "off"))


def _grid(model, dtype, swapped):
    """f_r at every (ωi class, ωo class, partner) from one call, (12, 12, 4) + channels, and
    {(i, j): what went wrong} for the pairs that raise — found, if the call raised, pair by
    pair (one ωi against its four ωo, a call of its own)."""
    wi, wo = CLASS_VECTORS.astype(dtype)[:, None, None, :], PARTNER_VECTORS.astype(dtype)[None]
    f = _evaluate(model.eval, *((wo, wi) if swapped else (wi, wo)))
    if not isinstance(f, Exception):
        return f, {}
    chan = () if model.channels is None else (model.channels,)
    grid, errors = np.full(PAIRS + (len(PARTNERS),) + chan, np.nan, dtype), {}
    for i, j in np.ndindex(PAIRS):
        a, b = CLASS_VECTORS[i].astype(dtype), PARTNER_VECTORS[j].astype(dtype)
        r = _evaluate(model.eval, *((b, a) if swapped else (a, b)))
        if isinstance(r, Exception) or r.dtype != dtype or r.shape != grid.shape[2:]:
            errors[i, j] = repr(r) if isinstance(r, Exception) else f"dtype {r.dtype}, shape {r.shape}"
        else:
            grid[i, j] = r
    if not errors:  # a batch must not fail where each of its pairs passes
        errors = dict.fromkeys(np.ndindex(PAIRS), f"the batched call raised {f!r}, no pair alone does")
    return grid, errors


def _singles(model, dtype):
    """f_r(ωi → mirror partner of ωo) by single-vector calls, (12, 12) + channels, and
    {(i, j): what went wrong} (an exception, or a dtype or shape other than the model's)."""
    chan = () if model.channels is None else (model.channels,)
    f, errors = np.full(PAIRS + chan, np.nan, dtype), {}
    for i, j in np.ndindex(PAIRS):
        r = _evaluate(model.eval, CLASS_VECTORS[i].astype(dtype), PARTNER_VECTORS[j, MIRROR].astype(dtype))
        if isinstance(r, Exception) or r.dtype != dtype or r.shape != chan:
            errors[i, j] = repr(r) if isinstance(r, Exception) else f"dtype {r.dtype}, shape {r.shape}"
        else:
            f[i, j] = r
    return f, errors


def _convention_failures(model_name, form, f, kinds, floor, dtype, errors, partners):
    """(case, value, bound) for every call that went wrong (``errors``) and every entry of f
    (12, 12[, 4 partners][, C]) breaking the convention of its pair's kind (module notes)."""
    failures = [((model_name, NAMES[i], NAMES[j], form), what, f"a {np.dtype(dtype).name} result")
                for (i, j), what in errors.items()]
    k = kinds.reshape(PAIRS + (1,) * (f.ndim - 2))
    floor = np.asarray(floor, dtype) * (1 - 1e-6)
    ok = np.where(k == "nan", np.isnan(f), np.where(k == "above", np.isfinite(f) & (f >= floor), (f == 0) & ~np.signbit(f)))
    for i, j in errors:
        ok[i, j] = True  # reported above
    floor = np.broadcast_to(floor, f.shape)
    for idx in map(tuple, np.argwhere(~ok)):
        where = form + (f", ωo partner {PARTNERS[idx[2]]}" if partners else "") + (
            f", channel {idx[-1]}" if len(idx) > 2 + partners else "")
        kind = kinds[idx[:2]]
        expected = "NaN" if kind == "nan" else "+0.0" if kind == "off" else f"finite and >= {floor[idx]}"
        failures.append(((model_name, NAMES[idx[0]], NAMES[idx[1]], where), str(f[idx]), expected))
    return failures


@pytest.mark.parametrize("dtype", [np.float64, np.float32], ids=["f64", "f32"])
def test_every_model_at_every_direction_pair(dtype):
    kinds = _pair_kinds(dtype)
    failures = []
    for name, (model, floor) in ZOO.items():
        chan = () if model.channels is None else (model.channels,)
        for form, swapped in (("f(ωi→ωo)", False), ("f(ωo→ωi)", True)):
            f, errors = _grid(model, dtype, swapped)
            if f.dtype != dtype or f.shape != PAIRS + (len(PARTNERS),) + chan:
                errors = dict.fromkeys(np.ndindex(PAIRS), f"dtype {f.dtype}, shape {f.shape}")
                f = np.full(PAIRS + (len(PARTNERS),) + chan, np.nan, dtype)
            failures += _convention_failures(name, form, f, kinds, floor, dtype, errors, partners=True)
        f, errors = _singles(model, dtype)
        failures += _convention_failures(name, "f(ωi→ωo) of single vectors", f, kinds, floor, dtype, errors, partners=False)
    assert_no_failing_cases(failures, len(ZOO) * kinds.size, f"f_r of every model at every (ωi, ωo) class pair, "
                            f"{np.dtype(dtype).name} (model, ωi class, ωo class, form)", key=lambda case: case[:3])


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


GRAZING_COSINES = np.array([0.0, 5e-324, 1e-300, 1e-12, 0.5, 1.0 - 1e-16, 1.0])
CONDUCTOR_COSINES = np.array([0.0, 5e-324, 1e-300, 1e-12, 0.5, 1.0])
BEYOND_CRITICAL = 4  # the first four cosines are beyond the critical angle of every ior < 1 here
IORS = np.array([1e-300, 1e-12, 1 / 1.5, 1.0, 1.5, MAX_INDEX])
ETAS = np.array([1e-300, 0.2, 1.0, 3.0, MAX_INDEX])
KS = np.array([0.0, 1e-300, 3.0, MAX_INDEX])


def _by_parameter(fn, grid_args, one_args, shape):
    """fn over every parameter at once, (parameters..., cosines), and {index: exception}: if
    the broadcast call raised, parameter by parameter (a batch must not fail where each passes)."""
    f = _evaluate(fn, *grid_args)
    if not isinstance(f, Exception):
        return f, {}
    grid, errors = np.full(shape, np.nan), {}
    for idx in np.ndindex(shape[:-1]):
        r = _evaluate(fn, *one_args(idx))
        if isinstance(r, Exception):
            errors[idx] = repr(r)
        else:
            grid[idx] = r
    return grid, errors or dict.fromkeys(np.ndindex(shape[:-1]), f"the batched call raised {f!r}, no parameter alone does")


def _reflectance_failures(case, cosines, f, errors, must_be_one):
    """(case, value, bound) for every call that raised and every F outside [0, 1] (or != 1 where
    ``must_be_one``), f (parameters..., cosines)."""
    failures = [(case(idx) + ("any cosine",), what, "no exception") for idx, what in errors.items()]
    ok = (f >= 0) & (f <= 1) & np.where(must_be_one, f == 1.0, True)
    for idx in np.ndindex(f.shape[:-1]):
        ok[idx] |= idx in errors  # reported above
    for *idx, c in np.argwhere(~ok):
        expected = "1.0 (beyond the critical angle)" if must_be_one[tuple(idx) + (c,)] else "in [0, 1]"
        failures.append((case(tuple(idx)) + (f"cos {float(cosines[c])!r}",), str(f[tuple(idx) + (c,)]), expected))
    return failures


def test_fresnel_at_grazing_cosines_and_extreme_indices():
    # TIR at a tiny cosine used to overflow (n² − 1)/c²; n² underflowed in Schlick
    must_be_one = (IORS[:, None] < 1) & (np.arange(len(GRAZING_COSINES)) < BEYOND_CRITICAL)
    failures = []
    for name, fn in (("exact", fresnel_dielectric), ("schlick", fresnel_schlick)):
        f, errors = _by_parameter(fn, (GRAZING_COSINES, IORS[:, None]), lambda idx: (GRAZING_COSINES, IORS[idx[0]]),
                                  (len(IORS), len(GRAZING_COSINES)))
        failures += _reflectance_failures(lambda idx: (name, f"ior {float(IORS[idx[0]])!r}"), GRAZING_COSINES, f, errors, must_be_one)
    assert_no_failing_cases(failures, 2 * len(IORS), "dielectric Fresnel (fresnel, ior)", key=lambda case: case[:2])


def test_conductor_at_grazing_cosines_and_extreme_indices():
    c = CONDUCTOR_COSINES
    shape = (len(ETAS), len(KS), len(c))
    f, errors = _by_parameter(fresnel_conductor, (c, ETAS[:, None, None], KS[None, :, None]),
                              lambda idx: (c, ETAS[idx[0]], KS[idx[1]]), shape)
    failures = _reflectance_failures(lambda idx: (f"eta {float(ETAS[idx[0]])!r}", f"k {float(KS[idx[1]])!r}"), c, f, errors,
                                     np.zeros(shape, bool))
    assert_no_failing_cases(failures, len(ETAS) * len(KS), "conductor Fresnel (eta, k)", key=lambda case: case[:2])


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


def _albedos(model, dtype, classes, single):
    """directional_albedo at the ωi of ``classes`` (indices into NAMES), (n,) + channels: in
    one call, or as single vectors (``single``, or to find which ωi make the one call raise);
    and {position: what went wrong} (an exception, or a dtype or shape other than expected)."""
    chan = () if model.channels is None else (model.channels,)
    vectors = CLASS_VECTORS[classes].astype(dtype)
    a = np.full((len(classes),) + chan, np.nan)
    if not single:
        batch = _evaluate(directional_albedo, model, vectors)
        if not isinstance(batch, Exception):
            if batch.dtype == np.float64 and batch.shape == a.shape:
                return batch, {}
            return a, dict.fromkeys(range(len(classes)), f"the one call gave dtype {batch.dtype}, shape {batch.shape}")
    errors = {}
    for n, v in enumerate(vectors):
        r = _evaluate(directional_albedo, model, v)
        if isinstance(r, Exception) or r.dtype != np.float64 or r.shape != chan:
            errors[n] = repr(r) if isinstance(r, Exception) else f"dtype {r.dtype}, shape {r.shape}"
        else:
            a[n] = r
    if not single and not errors:  # a batch must not fail where each of its directions passes
        errors = dict.fromkeys(range(len(classes)), f"the one call raised {batch!r}, no ωi alone does")
    return a, errors


def _albedo_failures(model_name, form, a, kinds, bounded, errors):
    """(case, value, bound) for every call that went wrong and every albedo (n[, C]) breaking
    the convention of its ωi's kind (NaN; +0; finite, >= 0 and, if ``bounded``, <= 1 + 1e-6)."""
    failures = [((model_name, name, form), what, "a float64 result") for name, what in errors.items()]
    k = kinds.reshape(kinds.shape + (1,) * (a.ndim - 1))
    above = np.isfinite(a) & (a >= 0) & ((a <= 1 + 1e-6) if bounded else True)
    ok = np.where(k == "nan", np.isnan(a), np.where(k == "above", above, (a == 0) & ~np.signbit(a)))
    ok[list(errors)] = True  # reported above
    expected = {"nan": "NaN", "off": "+0.0", "above": "finite and in [0, 1 + 1e-6]" if bounded else "finite and >= 0"}
    for idx in map(tuple, np.argwhere(~ok)):
        where = form + (f", channel {idx[1]}" if len(idx) > 1 else "")
        failures.append(((model_name, idx[0], where), str(a[idx]), expected[kinds[idx[0]]]))
    return failures


@pytest.mark.parametrize("dtype", [np.float64, np.float32], ids=["f64", "f32"])
def test_directional_albedo_at_every_incidence_class(dtype):
    """Every model at every incidence class in one call (the quadrature integrates each ωi on
    its own), and as single vectors (the 0-d result) at every class not integrated and at the
    normal. A case is (model, ωi class, dtype); a failure lists every failing one."""
    kinds = np.array([_kind(name, dtype) for name in NAMES])
    single = [i for i, kind in enumerate(kinds) if kind != "above"] + [NAMES.index("normal")]
    failures = []
    for model_name in ALBEDO_MODELS:
        model = ZOO[model_name][0]
        bounded = _within_energy_bound(model)
        for form, classes in (("one call for all classes", list(range(len(NAMES)))), ("single vector", single)):
            a, errors = _albedos(model, dtype, classes, single=form == "single vector")
            found = _albedo_failures(model_name, form, a, kinds[classes], bounded, errors)
            failures += [((m, NAMES[classes[n]], where), value, bound) for (m, n, where), value, bound in found]
    assert_no_failing_cases(failures, len(ALBEDO_MODELS) * len(NAMES), f"directional albedo of every model at every "
                            f"incidence class, {np.dtype(dtype).name} (model, ωi class, form)", key=lambda case: case[:2])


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
