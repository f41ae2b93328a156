"""Fresnel reflectance for unpolarized light: dielectric (exact and Schlick) and conductor.

All functions take the cosine of the angle of incidence (for a microfacet BRDF, c = ωi·h)
and broadcast over any shapes. Results lie in [0, 1] for every input that makes physical
sense; NaN in gives NaN out without warnings.

References: Cook & Torrance 1982 (the slides' form of the dielectric term); Schlick 1994;
the conductor formula as in pbrt-v3 (``FrConductor``) and Mitsuba 3 (``fresnel_conductor``).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from .geometry import as_cosines

#: Largest index (real part or extinction coefficient) accepted: far above any material's
#: (metals in the far infrared reach k ~ 1e2), and small enough that n², k⁴ and η²k² stay
#: far from overflow.
MAX_INDEX = 1e10


def _cosines(cos_theta: npt.ArrayLike) -> np.ndarray:
    """cos θ in [0, 1] up to rounding (clamped; further out raises, see :func:`as_cosines`), as float64."""
    return as_cosines(cos_theta, "fresnel: cos_theta", lo=0.0, hi=1.0).astype(float, copy=False)


def _positive(x: npt.ArrayLike, name: str) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    bad = (x <= 0) | (x > MAX_INDEX)  # NaN compares False and passes (NaN out)
    if np.any(bad):
        raise ValueError(f"fresnel: {name} must be > 0 and <= {MAX_INDEX:g}, got {x[bad].ravel()[0]!r}")
    return x


def fresnel_dielectric(cos_theta: npt.ArrayLike, ior: npt.ArrayLike) -> np.ndarray:
    """Exact unpolarized Fresnel reflectance of a dielectric interface (the slides' form).

    F = ½ ((g − c)/(g + c))² (1 + ((c(g + c) − 1)/(c(g − c) + 1))²), g = √(n² + c² − 1).

    Parameters
    ----------
    cos_theta : array_like
        Cosine of the angle of incidence, in [0, 1].
    ior : array_like
        Relative index of refraction n = n_transmitted / n_incident (> 0). n < 1 (light
        leaving a denser medium) gives total internal reflection, F = 1, beyond the critical
        angle; n = 1 (no interface) gives F = 0.

    Notes
    -----
    g − c is evaluated as (n² − 1)/(g + c), so that indices close to 1 keep their digits
    (plain g − c cancels), and the second ratio as (cg − s²)/(cg + s²), s² = 1 − c², which
    equals it and does not cancel (c(g − c) + 1 is 1 − 1 at c = 1 for n → 0). Its
    denominator is 0 only at c = 1 with g = 0 — n² lost to rounding in g² = n² − 1 + c²
    for n < ~1e-8 —, where the ratio is its limit 1. The only 0/0 of the first ratio,
    n = 1 at c = 0, is the n = 1 case.
    Total internal reflection is masked before the divisions (there g = 0, and g + c = c
    may be as small as a grazing cosine: (n² − 1)/c² would overflow).
    """
    c = _cosines(cos_theta)
    n = _positive(ior, "ior")
    c, n = np.broadcast_arrays(c, n)
    n2m1 = (n - 1.0) * (n + 1.0)
    g2 = n2m1 + c * c
    tir = g2 < 0
    g = np.sqrt(np.where(tir, 0.0, g2))
    gpc = g + c
    matched = n == 1.0
    safe_gpc = np.where(matched | tir | (gpc == 0), 1.0, gpc)
    gmc = n2m1 / safe_gpc
    a = gmc / safe_gpc
    s2 = (1.0 - c) * (1.0 + c)
    cg = c * g
    den_b = cg + s2
    b = np.where(den_b > 0, (cg - s2) / np.where(den_b > 0, den_b, 1.0), 1.0)
    f = 0.5 * a * a * (1.0 + b * b)
    f = np.where(tir, 1.0, f)
    return np.where(matched, 0.0, np.clip(f, 0.0, 1.0))


def fresnel_schlick(cos_theta: npt.ArrayLike, ior: npt.ArrayLike) -> np.ndarray:
    """Schlick's approximation F0 + (1 − F0)(1 − c)⁵, F0 = ((n − 1)/(n + 1))².

    For n < 1 the approximation is applied with the cosine of the *transmitted* angle (the
    usual correction), and F = 1 beyond the critical angle. n = 1 returns F = 0: an
    index-matched interface does not reflect, while the bare formula would leave (1 − c)⁵ —
    so Schlick's F steps there (n = 1 + 1e-12 gives (1 − c)⁵); use "exact" near n = 1.
    """
    c = _cosines(cos_theta)
    n = _positive(ior, "ior")
    c, n = np.broadcast_arrays(c, n)
    f0 = ((n - 1.0) / (n + 1.0)) ** 2
    n2, s2 = n * n, 1.0 - c * c
    dense = n < 1.0
    tir = dense & (s2 > n2)  # sin²θt = s²/n² > 1, tested without dividing (n² may underflow)
    sin2_t = s2 / np.where(dense & ~tir & (n2 > 0), n2, 1.0)  # only used where dense and not TIR
    cos_t = np.sqrt(as_cosines(1.0 - sin2_t, "fresnel_schlick: cos²θt", lo=0.0, hi=1.0))
    c_eff = np.where(dense & ~tir, cos_t, c)
    f = f0 + (1.0 - f0) * (1.0 - c_eff) ** 5
    f = np.where(tir, 1.0, f)
    return np.where(n == 1.0, 0.0, f)


def fresnel_conductor(cos_theta: npt.ArrayLike, eta: npt.ArrayLike, k: npt.ArrayLike) -> np.ndarray:
    """Unpolarized Fresnel reflectance of a conductor with complex index η + ik.

    Parameters
    ----------
    cos_theta : array_like
        Cosine of the angle of incidence, in [0, 1].
    eta, k : array_like
        Real part (> 0) and extinction coefficient (>= 0) of the relative complex index.
        k = 0 reduces to :func:`fresnel_dielectric`.
    """
    c = _cosines(cos_theta)
    eta = _positive(eta, "eta")
    k = np.asarray(k, dtype=float)
    bad = (k < 0) | (k > MAX_INDEX)
    if np.any(bad):
        raise ValueError(f"fresnel: k must be >= 0 and <= {MAX_INDEX:g}, got {k[bad].ravel()[0]!r}")
    c, eta, k = np.broadcast_arrays(c, eta, k)
    c2 = c * c
    s2 = 1.0 - c2
    t0 = eta * eta - k * k - s2
    a2pb2 = np.sqrt(t0 * t0 + 4.0 * eta * eta * k * k)
    a = np.sqrt(np.maximum(0.5 * (a2pb2 + t0), 0.0))
    t1 = a2pb2 + c2
    t2 = 2.0 * a * c
    den_s = t1 + t2
    # den_s = 0 only at c = 0 with η = 1, k = 0 (no interface, grazing): F = 0 there.
    degenerate = den_s == 0
    rs = (t1 - t2) / np.where(degenerate, 1.0, den_s)
    t3 = c2 * a2pb2 + s2 * s2
    t4 = t2 * s2
    den_p = t3 + t4
    rp = rs * (t3 - t4) / np.where(den_p == 0, 1.0, den_p)
    f = np.clip(0.5 * (rp + rs), 0.0, 1.0)
    return np.where(degenerate | ((eta == 1.0) & (k == 0.0)), 0.0, f)
