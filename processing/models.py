"""Analytic BRDF models: Lambert, classic Phong, modified Phong, Cook–Torrance.

Every model has ``eval(wi, wo)``: arrays of unit vectors (..., 3) in the local frame
(normal +z, both directions pointing away from the surface), broadcast against each other,
returning f_r [1/sr] with the broadcast leading shape. Parameters given as length-C arrays
(e.g. RGB) add a trailing channel axis of length C; scalars add none.

Conventions pinned down here (and tested):

- f_r = 0 wherever ωi or ωo is at or below the horizon (cos θ <= 0) — never NaN or inf.
- Direction vectors must be unit length within :data:`processing.geometry.UNIT_TOLERANCE`
  (they are then renormalized); anything further off raises ``ValueError``.
- NaN in either direction gives NaN out, silently; every other input gives a finite value.
- Work is done in float64; the result has the floating dtype of the inputs (float32 in,
  float32 out — accurate to float32, since nothing was computed in float32).

References: the lecture slides (chapter 12; our conventions: docs/conventions.md); Cook &
Torrance 1982; Lewis 1994 (modified Phong normalization); Walter et al. 2007.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import numpy.typing as npt

from .albedo import directional_albedo
from .fresnel import MAX_INDEX, fresnel_conductor, fresnel_dielectric, fresnel_schlick
from .geometry import as_cosines, as_directions, mirror
from .microfacet import (
    MIN_ROUGHNESS,
    beckmann,
    beckmann_from,
    check_roughness,
    g_smith_beckmann,
    g_vcavity,
    gaussian,
    gaussian_from,
    smith_g1_from,
)

__all__ = [
    "BRDF", "Lambert", "Phong", "ModifiedPhong", "CookTorrance", "directional_albedo",
    "fresnel_dielectric", "fresnel_schlick", "fresnel_conductor", "beckmann", "gaussian",
    "g_vcavity", "g_smith_beckmann", "MIN_ROUGHNESS",
]

#: Floor on cos θ in denominators (1/cos θi of classic Phong, 1/(cos θi cos θo) of
#: Cook–Torrance). Only directions within 1e-12 rad of the horizon are affected; they get a
#: large finite value instead of inf.
COS_FLOOR = 1e-12


class BRDF:
    """Base class: parameter handling, input checks and the horizon/NaN conventions.

    Subclasses implement ``_eval(wi, wo, cos_i, cos_o)`` on float64 directions strictly
    above the horizon and return f_r without the channel axis handling of masks.
    """

    #: Whether f_r(ωi, ωo) = f_r(ωo, ωi) holds for every parameter choice.
    reciprocal = True
    #: Whether ∫ f_r cos θo dωo <= 1 holds whenever the model's own bound on its
    #: parameters does (documented per model).
    energy_conserving = True
    #: Where the model's lobe is rotationally symmetric, for :func:`directional_albedo`:
    #: "mirror" (around the mirror direction, in ωo) or "half" (around n, in half vectors).
    albedo_space = "mirror"

    def _set_params(self, **params: np.ndarray) -> None:
        channels: int | None = None
        self._params = {}
        for key, value in params.items():
            arr = np.asarray(value)
            if arr.ndim > 1 or arr.size == 0:
                raise ValueError(f"{type(self).__name__}: {key} must be a scalar or a 1-D array of channels, "
                                 f"got shape {arr.shape}")
            if arr.ndim == 1:
                if channels not in (None, arr.shape[0]):
                    raise ValueError(
                        f"{type(self).__name__}: {key} has {arr.shape[0]} channels "
                        f"but an earlier parameter has {channels}"
                    )
                channels = arr.shape[0]
            self._params[key] = arr
        self.channels = channels

    def _real(self, key: str, value: npt.ArrayLike, *, low: float = 0.0, low_open: bool = False,
              high: float = np.inf) -> np.ndarray:
        arr = np.asarray(value)
        if np.iscomplexobj(arr) or not np.issubdtype(arr.dtype, np.number):
            raise ValueError(f"{type(self).__name__}: {key} must be a real number (or array), got {value!r}")
        arr = arr.astype(float)
        bad = ~np.isfinite(arr) | ((arr <= low) if low_open else (arr < low)) | (arr > high)
        if np.any(bad):
            op = ">" if low_open else ">="
            upto = f" and <= {high:g}" if np.isfinite(high) else ""
            raise ValueError(f"{type(self).__name__}: {key} must be finite and {op} {low:g}{upto}, "
                             f"got {float(arr[bad].ravel()[0])!r}")
        return arr

    def _c(self, x: np.ndarray) -> np.ndarray:
        """Give a per-direction array the trailing channel axis, if the model has one."""
        return x[..., None] if self.channels is not None else x

    def eval(self, wi: npt.ArrayLike, wo: npt.ArrayLike) -> np.ndarray:
        """f_r(ωi → ωo) [1/sr] for unit directions (..., 3); see the module notes."""
        wi, wo = np.asarray(wi), np.asarray(wo)
        out_dtype = np.result_type(wi.dtype, wo.dtype, np.float16)  # a floating type; float32 stays
        wi = as_directions(wi, f"{type(self).__name__}.eval wi", dtype=np.float64)
        wo = as_directions(wo, f"{type(self).__name__}.eval wo", dtype=np.float64)
        wi, wo = np.broadcast_arrays(wi, wo)
        nan = np.isnan(wi).any(axis=-1) | np.isnan(wo).any(axis=-1)
        if nan.any():  # compute on a harmless stand-in, then put the NaN back
            pole = np.array([0.0, 0.0, 1.0])
            wi = np.where(nan[..., None], pole, wi)
            wo = np.where(nan[..., None], pole, wo)
        cos_i, cos_o = wi[..., 2], wo[..., 2]
        above = (cos_i > 0) & (cos_o > 0)
        f = self._eval(wi, wo, cos_i, cos_o, above)
        f = np.where(self._c(above), f, 0.0)
        if nan.any():
            f = np.where(self._c(nan), np.nan, f)
        return f.astype(out_dtype, copy=False)

    def _eval(self, wi: np.ndarray, wo: np.ndarray, cos_i: np.ndarray, cos_o: np.ndarray,
              above: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v.tolist()!r}" for k, v in self._params.items())
        return f"{type(self).__name__}({args})"


class Lambert(BRDF):
    """Perfectly diffuse reflector: f_r = ρ/π. Energy conserving for ρ <= 1; white furnace
    (albedo exactly 1) for ρ = 1.

    Parameters
    ----------
    albedo : float or array (C,)
        Reflectance ρ in [0, 1].
    """

    def __init__(self, albedo: npt.ArrayLike) -> None:
        rho = self._real("albedo", albedo)
        if np.any(rho > 1):
            raise ValueError(f"Lambert: albedo must lie in [0, 1] (a reflectance), got {rho.tolist()!r}")
        self._set_params(albedo=rho)

    def _eval(self, wi: np.ndarray, wo: np.ndarray, cos_i: np.ndarray, cos_o: np.ndarray,
              above: np.ndarray) -> np.ndarray:
        return self._c(np.ones_like(cos_i)) * (self._params["albedo"] / np.pi)


class Phong(BRDF):
    """The classic Phong model written as a BRDF, exactly as the slides do:

    f_r = kd + ks · max(r·ωo, 0)ⁿ / cos θi,   r = mirror direction of ωi.

    Isotropic, but **neither reciprocal nor energy conserving** (kd has no 1/π, and the
    1/cos θi of the lobe grows without bound towards grazing incidence). cos θi is floored
    at :data:`COS_FLOOR` so that grazing light gives a large finite value.

    Parameters
    ----------
    kd, ks : float or array (C,)
        Diffuse and specular coefficients (>= 0).
    exponent : float or array (C,)
        Phong exponent n (>= 0; tested up to 1e6).
    """

    reciprocal = False
    energy_conserving = False

    def __init__(self, kd: npt.ArrayLike, ks: npt.ArrayLike, exponent: npt.ArrayLike) -> None:
        self._set_params(kd=self._real("kd", kd), ks=self._real("ks", ks), exponent=self._real("exponent", exponent))

    def _eval(self, wi: np.ndarray, wo: np.ndarray, cos_i: np.ndarray, cos_o: np.ndarray,
              above: np.ndarray) -> np.ndarray:
        p = self._params
        lobe = _phong_lobe(wi, wo, p["exponent"], self._c)
        return p["kd"] + p["ks"] * lobe / self._c(np.maximum(cos_i, COS_FLOOR))


class ModifiedPhong(BRDF):
    """The modified (energy-normalized, reciprocal) Phong model of the slides:

    f_r = kd/π + ks · (n + 2)/(2π) · max(r·ωo, 0)ⁿ.

    Energy conserving for kd + ks <= 1; at normal incidence the lobe's albedo is exactly ks.

    Parameters
    ----------
    kd, ks : float or array (C,)
        Diffuse and specular reflectances (>= 0).
    exponent : float or array (C,)
        Phong exponent n (>= 0; tested up to 1e6). n = 0 makes the lobe a second
        Lambertian term ks/π.
    """

    def __init__(self, kd: npt.ArrayLike, ks: npt.ArrayLike, exponent: npt.ArrayLike) -> None:
        self._set_params(kd=self._real("kd", kd), ks=self._real("ks", ks), exponent=self._real("exponent", exponent))

    def _eval(self, wi: np.ndarray, wo: np.ndarray, cos_i: np.ndarray, cos_o: np.ndarray,
              above: np.ndarray) -> np.ndarray:
        p = self._params
        n = p["exponent"]
        lobe = _phong_lobe(wi, wo, n, self._c)
        return p["kd"] / np.pi + p["ks"] * (n + 2.0) / (2.0 * np.pi) * lobe


def _half_vector_and_cosine(wi: np.ndarray, wo: np.ndarray, above: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """h = (ωi + ωo)/|ωi + ωo| and c = ωi·h where ``above``; h = ωi + ωo and c = 1 elsewhere.

    For unit vectors ωi·h = (1 + ωi·ωo)/|s| = |s|/2 exactly (s = ωi + ωo, |s|² = 2 + 2ωi·ωo),
    so c is taken as |s|/2: non-negative by construction, and accurate where the dot
    product is not — ωi ≈ −ωo, both a hair above the horizon, where ωi·s is the rounding
    of 1 + ωi·ωo ≈ 0 divided by a tiny |s|. ``above`` ⇒ s_z > 0 ⇒ s ≠ 0; but |s|² underflows
    to 0 when s_z < ~1e-154 and s is vertical (ωi, ωo at opposite azimuths, both within
    1e-154 of the horizon), so those rows are normalized after scaling s by its largest
    component (a rare path: it costs nothing unless some row needs it).
    """
    s = wi + wo
    s2 = np.einsum("...i,...i->...", s, s)
    tiny = above & (s2 < 1e-290)
    if np.any(tiny):
        scale = np.where(tiny, np.max(np.abs(s), axis=-1), 1.0)  # > 0 where tiny (s_z > 0)
        t = s / scale[..., None]
        length = np.sqrt(np.einsum("...i,...i->...", t, t)) * scale
        h = np.where(above[..., None], t / np.where(above, length / scale, 1.0)[..., None], s)
    else:
        length = np.sqrt(np.where(above, s2, 1.0))
        h = s / length[..., None]
    c = as_cosines(np.where(above, 0.5 * length, 1.0), "CookTorrance: cos(wi, h)", lo=0.0, hi=1.0)
    return h, c


def _phong_lobe(wi: np.ndarray, wo: np.ndarray, n: np.ndarray, chan: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    """max(r·ωo, 0)ⁿ, evaluated as exp(n · log1p(−|r − ωo|²/2)).

    r·ωo = 1 − |r − ωo|²/2 exactly for unit vectors, and the right-hand side keeps the
    digits near the peak that matter when n is 1e6 (where r·ωo = 1 − 5e-9 at the lobe's
    half width). For n = 0 the lobe is 1 everywhere (0⁰ = 1, as max((r·v)ⁿ, 0) of the slides).
    """
    d = mirror(wi) - wo
    half_d2 = 0.5 * np.einsum("...i,...i->...", d, d)
    positive = half_d2 < 1.0  # r·ωo > 0
    log_cos = np.log1p(-np.where(positive, half_d2, 0.0))
    lobe = np.exp(n * chan(log_cos))
    return np.where(chan(positive), lobe, np.where(n == 0, 1.0, 0.0))


class CookTorrance(BRDF):
    """Cook–Torrance microfacet BRDF in the slides' form:

    f_r = kd/π + ks · F · G · D / (π cos θi cos θo).

    With the slides' Beckmann D = 1/(4 m² cos⁴γ) · exp(−(tan γ/m)²) this is identical to the
    normalized microfacet form ks · F · G · D_n / (4 cos θi cos θo) with
    D_n = exp(−tan²γ/m²)/(π m² cos⁴γ) (:func:`beckmann`), since D = (π/4) D_n; the code
    evaluates the latter. With ``distribution="gaussian"`` D is the slides' (unnormalized)
    Gaussian, so the model need not conserve energy (``energy_conserving`` is False then).

    Parameters
    ----------
    kd, ks : float or array (C,)
        Diffuse reflectance and specular weight (>= 0).
    roughness : float or array (C,)
        m, the RMS microfacet slope, in [MIN_ROUGHNESS, 1e3] (tested 1e-4 … 1).
    ior : float, complex or array (C,)
        Relative index of refraction. Real and > 0 for ``fresnel`` "exact" / "schlick"
        (ior = 1 reflects nothing, ior < 1 gives total internal reflection); complex n + ik
        (k >= 0) for "conductor". Real part and k at most
        :data:`processing.fresnel.MAX_INDEX` (1e10).
    distribution : {"beckmann", "gaussian"}
    fresnel : {"exact", "schlick", "conductor"}
    geometry : {"v-cavity", "smith"}
        V-cavity shadowing of the slides, or the separable Smith term for Beckmann (exact
        erf form).
    """

    albedo_space = "half"
    DISTRIBUTIONS = ("beckmann", "gaussian")
    FRESNELS = ("exact", "schlick", "conductor")
    GEOMETRIES = ("v-cavity", "smith")

    def __init__(self, kd: npt.ArrayLike, ks: npt.ArrayLike, roughness: npt.ArrayLike, ior: npt.ArrayLike,
                 distribution: str = "beckmann", fresnel: str = "exact", geometry: str = "v-cavity") -> None:
        for key, value, allowed in (
            ("distribution", distribution, self.DISTRIBUTIONS),
            ("fresnel", fresnel, self.FRESNELS),
            ("geometry", geometry, self.GEOMETRIES),
        ):
            if value not in allowed:
                raise ValueError(f"CookTorrance: {key} must be one of {', '.join(allowed)}; got {value!r}")
        self.distribution, self.fresnel, self.geometry = distribution, fresnel, geometry
        self.energy_conserving = distribution == "beckmann"
        ior = np.asarray(ior)
        if fresnel == "conductor":
            if not np.issubdtype(ior.dtype, np.number):
                raise ValueError(f"CookTorrance: ior must be a complex number n + ik, got {ior!r}")
            eta = self._real("ior (real part)", ior.real, low=0.0, low_open=True, high=MAX_INDEX)
            k = self._real("ior (imaginary part k)", ior.imag, high=MAX_INDEX)
            ior_params = {"eta": eta, "k": k}
        else:
            if np.iscomplexobj(ior) and np.any(ior.imag != 0):
                raise ValueError(
                    f"CookTorrance: fresnel={fresnel!r} takes a real ior; got {ior.tolist()!r} "
                    "(use fresnel='conductor' for n + ik)"
                )
            ior_params = {"ior": self._real("ior", np.real(ior), low=0.0, low_open=True, high=MAX_INDEX)}
        self._set_params(
            kd=self._real("kd", kd),
            ks=self._real("ks", ks),
            roughness=check_roughness(self._real("roughness", roughness), "CookTorrance"),
            **ior_params,
        )

    def __repr__(self) -> str:
        options = f", distribution={self.distribution!r}, fresnel={self.fresnel!r}, geometry={self.geometry!r}"
        return super().__repr__()[:-1] + options + ")"

    def _fresnel(self, c: np.ndarray) -> np.ndarray:
        p = self._params
        if self.fresnel == "exact":
            return fresnel_dielectric(c, p["ior"])
        if self.fresnel == "schlick":
            return fresnel_schlick(c, p["ior"])
        return fresnel_conductor(c, p["eta"], p["k"])

    def _eval(self, wi: np.ndarray, wo: np.ndarray, cos_i: np.ndarray, cos_o: np.ndarray,
              above: np.ndarray) -> np.ndarray:
        p = self._params
        m = p["roughness"]
        h, c = _half_vector_and_cosine(wi, wo, above)
        cos_h = h[..., 2]
        sin2_h = h[..., 0] ** 2 + h[..., 1] ** 2  # exact near the pole, unlike 1 − cos²
        if self.distribution == "beckmann":
            d_n = beckmann_from(self._c(cos_h * cos_h), self._c(sin2_h), m)
        else:  # the slides' Gaussian in the slides' form: ks F G D / (π ci co) = ks F G (4D/π) / (4 ci co)
            gamma = np.arctan2(np.sqrt(sin2_h), cos_h)
            d_n = (4.0 / np.pi) * gaussian_from(self._c(gamma), m)
        if self.geometry == "v-cavity":
            g = self._c(g_vcavity(wi, wo, h))
        else:
            g = smith_g1_from(self._c(cos_i), self._c(np.hypot(wi[..., 0], wi[..., 1])), m) * smith_g1_from(
                self._c(cos_o), self._c(np.hypot(wo[..., 0], wo[..., 1])), m
            )
        f = self._fresnel(self._c(c))
        denom = 4.0 * np.maximum(cos_i, COS_FLOOR) * np.maximum(cos_o, COS_FLOOR)
        return p["kd"] / np.pi + p["ks"] * f * g * d_n / self._c(denom)

