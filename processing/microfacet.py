"""Microfacet distributions and shadowing–masking terms for Cook–Torrance.

Conventions: m is the roughness (RMS slope; Mitsuba's Beckmann "alpha" is the same number),
γ = θh the angle between the normal n = +z and the half vector h.

References: Cook & Torrance 1982; Beckmann & Spizzichino 1963; Walter et al. 2007
("Microfacet models for refraction through rough surfaces") for the Smith term.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from scipy.special import erfc

from .geometry import as_cosines

#: Smallest roughness accepted. At 1e-7 the Beckmann peak 1/(π m²) ≈ 3e13 /sr is still a
#: comfortable double, and a lobe 2e-7 rad wide is far below any gonio's resolution.
MIN_ROUGHNESS = 1e-7

#: Below this cos θh the Beckmann and Gaussian distributions are exactly 0 for every
#: accepted roughness (m <= 1e3 keeps exp(−tan²θh/m²) < exp(−1e10)); cutting there avoids
#: the overflow of tan²θh = sin²/cos² at cos → 0.
_MIN_COS_H = 1e-8

#: Above this a = 1/(m tan θ) the Smith Λ is below 1e-300: G1 = 1 to double precision.
_A_LARGE = 30.0


def check_roughness(m: npt.ArrayLike, where: str = "roughness") -> np.ndarray:
    m = np.asarray(m, dtype=float)
    if np.any(~np.isfinite(m)) or np.any(m < MIN_ROUGHNESS) or np.any(m > 1e3):
        bad = m.ravel()[np.argmax(~np.isfinite(m.ravel()) | (m.ravel() < MIN_ROUGHNESS) | (m.ravel() > 1e3))]
        raise ValueError(f"{where}: roughness must be finite and in [{MIN_ROUGHNESS:g}, 1e3], got {float(bad)!r}")
    return m


def beckmann_from(cos2_h: np.ndarray, sin2_h: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Normalized Beckmann D from cos²θh and sin²θh (kept apart so near-pole sin² keeps its digits).

    D = 0 for cos²θh <= _MIN_COS_H² (a half vector at or below the horizon, where D is 0 to
    double precision anyway), masked before the division; NaN in gives NaN out.
    """
    off = cos2_h <= _MIN_COS_H**2  # NaN compares False and propagates below
    c2 = np.where(off, 1.0, cos2_h)
    m2 = m * m
    d = np.exp(-(sin2_h / c2) / m2) / (np.pi * m2 * c2 * c2)
    return np.where(off, 0.0, d)


def beckmann(cos_theta_h: npt.ArrayLike, m: npt.ArrayLike) -> np.ndarray:
    """Normalized Beckmann distribution D(h) [1/sr].

    D = exp(−tan²γ/m²) / (π m² cos⁴γ), which satisfies ∫ D(h) cos θh dωh = 1. The slides'
    form 1/(4 m² cos⁴γ) · exp(−(tan γ/m)²) is π/4 times this; see :class:`CookTorrance`.

    Parameters
    ----------
    cos_theta_h : array_like
        cos γ, in [−1, 1] (rounding-sized excursions are clamped, larger ones raise
        ``ValueError``); D = 0 for cos γ <= 0 (a half vector below the horizon). NaN gives NaN.
    m : array_like
        Roughness (RMS slope), in [MIN_ROUGHNESS, 1e3].
    """
    c = as_cosines(cos_theta_h, "beckmann: cos_theta_h").astype(float, copy=False)
    m = check_roughness(m)
    c2 = np.where(c > 0, c * c, np.where(np.isnan(c), np.nan, 0.0))  # |c| <= 1, so 1 − c² is in [0, 1]
    return beckmann_from(c2, 1.0 - c2, m)


def gaussian_from(theta_h: np.ndarray, m: np.ndarray) -> np.ndarray:
    """The slides' Gaussian D(γ) = 1/(m√(2π)) · exp(−γ²/(2m²)) from the angle γ itself."""
    return np.exp(-0.5 * (theta_h / m) ** 2) / (m * np.sqrt(2.0 * np.pi))


def gaussian(cos_theta_h: npt.ArrayLike, m: npt.ArrayLike) -> np.ndarray:
    """The slides' Gaussian microfacet distribution, D(γ) = 1/(m√(2π)) · exp(−γ²/(2m²)).

    Not normalized: ∫ D cos θh dωh ≈ √(2π)·m for small m (a normalized slides' D gives
    π/4), so a Cook–Torrance BRDF built on it loses most of its specular energy for smooth
    surfaces and can create energy for rough ones (m = 0.5 with the Smith term at
    θi = 85°: directional albedo 1.17 for a near-perfect conductor).
    cos γ must lie in [−1, 1] up to rounding (further out raises ``ValueError``); D = 0 for
    cos γ <= 0; NaN gives NaN.
    """
    c = as_cosines(cos_theta_h, "gaussian: cos_theta_h").astype(float, copy=False)
    m = check_roughness(m)
    return np.where(c <= 0, 0.0, gaussian_from(np.arccos(c), m))  # NaN compares False: NaN out


def g_vcavity(wi: npt.ArrayLike, wo: npt.ArrayLike, h: npt.ArrayLike) -> np.ndarray:
    """Shadowing–masking of symmetric V-cavities (Cook & Torrance 1982).

    G = min{1, 2(n·h)(n·ωo)/(ωo·h), 2(n·h)(n·ωi)/(ωo·h)} (ωi·h = ωo·h for the half vector).
    Returns 0 where either direction is at or below the horizon or ωo·h <= 0; NaN in gives
    NaN out. The quotient is only formed where it is < 1, so a tiny ωo·h (both directions a
    hair above the horizon) cannot overflow.
    """
    wi, wo, h = (np.asarray(a, dtype=float) for a in (wi, wo, h))
    nh, ni, no = h[..., 2], wi[..., 2], wo[..., 2]
    oh = np.einsum("...i,...i->...", wo, h)
    off = (ni <= 0) | (no <= 0) | (oh <= 0) | (nh <= 0)
    num = 2.0 * nh * np.minimum(ni, no)
    full = num >= oh  # G = 1 (NaN compares False: NaN reaches the quotient)
    g = num / np.where(off | full, 1.0, oh)
    g = np.where(off, 0.0, np.where(full, 1.0, g))
    return np.where(np.isnan(num + oh), np.nan, g)


def smith_g1_from(cos_v: npt.ArrayLike, sin_v: npt.ArrayLike, m: np.ndarray) -> np.ndarray:
    """Exact Smith G1 for Beckmann from cos θv and sin θv (sin θv >= 0): 1/(1 + Λ(a)).

    Λ(a) = (exp(−a²)/(a√π) − erfc(a)) / 2 with a = 1/(m tan θv) = cos θv/(m sin θv), i.e.
    G1 = 2a / (2a + exp(−a²)/√π − a·erfc(a)), which has no 1/a: directions a hair above the
    horizon (a → 0, G1 → 0) cannot overflow. Written with erfc, not erf − 1, to avoid
    cancellation. G1 = 0 for cos θv <= 0 (at or below the horizon), and G1 = 1 where
    a >= _A_LARGE (Λ is zero to double precision there, e.g. normal incidence,
    sin θv = 0); both cases are masked before the division cos θv/(m sin θv), which is
    only formed where its divisor is > 0. A NaN cos θv gives NaN, and so does a NaN sin θv
    unless cos θv <= 0 already makes G1 = 0.
    """
    cos_v, sin_v = np.asarray(cos_v, dtype=float), np.asarray(sin_v, dtype=float)
    msin = m * sin_v
    below = cos_v <= 0
    full = msin * _A_LARGE <= cos_v  # a >= _A_LARGE: G1 = 1
    small = ~(below | full)  # 0 < a < _A_LARGE, so m sin θv > 0 (or NaN)
    a = np.where(small, cos_v, 1.0) / np.where(small, msin, 1.0)
    two_a = 2.0 * a
    g1 = two_a / (two_a + np.exp(-a * a) / np.sqrt(np.pi) - a * erfc(a))
    return np.where(below, 0.0, np.where(full, 1.0, g1))


def g_smith_beckmann(wi: npt.ArrayLike, wo: npt.ArrayLike, m: npt.ArrayLike) -> np.ndarray:
    """Separable Smith shadowing–masking for Beckmann: G1(ωi)·G1(ωo), exact erf form.

    Parameters
    ----------
    wi, wo : array_like (..., 3)
        Unit directions pointing away from the surface.
    m : array_like
        Roughness. Mitsuba uses Walter's rational approximation of G1 instead, which differs
        from this exact form by up to ~3e-3.
    """
    wi, wo = np.asarray(wi, dtype=float), np.asarray(wo, dtype=float)
    m = check_roughness(m)
    g1i = smith_g1_from(wi[..., 2], np.hypot(wi[..., 0], wi[..., 1]), m)
    g1o = smith_g1_from(wo[..., 2], np.hypot(wo[..., 0], wo[..., 1]), m)
    return g1i * g1o
