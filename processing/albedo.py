"""Directional albedo ∫ f_r(ωi, ωo) cos θo dωo by deterministic quadrature.

A uniform grid over the hemisphere cannot resolve a lobe 1e-4 rad wide (roughness 1e-4,
Phong exponent 1e6). This rule puts polar coordinates (α, β) around the axis of the model's lobe, in the space
where the lobe is round (``model.albedo_space``): around the mirror direction r in ωo for
Phong lobes (``"mirror"``), around n in half-vector space for microfacet lobes (``"half"``;
ωo = 2(ωi·h)h − ωi, dωo = 4(ωi·h) dωh — in ωo space a grazing microfacet lobe is an
ellipse squeezed by cos θi, which no polar grid around r resolves). In both, the horizon
z(ωo) = 0 cuts each ring α = const in one symmetric
arc |β| <= β_max(α), known in closed form. The integrand is therefore smooth on every
ring, and Gauss–Legendre in β converges fast. In α the rule is composite Gauss–Legendre on
panels whose widths double from :data:`FINEST_PANEL_RAD` up to π, so a lobe of any width
down to that is resolved, with extra panel edges where a ring starts and stops crossing the horizon (and, around r,
at π/2 where max(r·ωo, 0) kinks).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from .geometry import as_cosines, as_directions

#: Width of the first α panel [rad]. Lobes much narrower than this (roughness < 1e-6) would
#: sit inside a single panel; MIN_ROUGHNESS keeps peaks >= 2e-7 rad wide and 24 nodes still
#: integrate those accurately.
FINEST_PANEL_RAD = 1e-6

#: How many directions ωi are integrated per batch (bounds the memory of the node arrays).
_BATCH = 8


def directional_albedo(model: Any, wi: npt.ArrayLike, n: int = 24) -> np.ndarray:
    """∫_Ω f_r(ωi → ωo) cos θo dωo for each ωi, accurate to ~1e-6 on smooth and stiff lobes.

    Parameters
    ----------
    model : BRDF
        Any model with ``eval(wi, wo)``; its ``albedo_space`` ("mirror", the default, or
        "half") says where its lobe is round.
    wi : array_like (..., 3)
        Unit incident directions (pointing away from the surface), checked and renormalized
        as by :func:`processing.geometry.as_directions` (far from unit length raises
        ``ValueError``).
    n : int
        Gauss–Legendre order per α panel; the azimuth uses 2n nodes. The default costs
        about 30,000 model evaluations per direction.

    Returns
    -------
    ndarray (...,) or (..., C)
        The directional albedo (float64); exactly 0 for ωi at or below the horizon, NaN for
        a NaN ωi (the models' convention).
    """
    if int(n) != n or n < 2:
        raise ValueError(f"directional_albedo: n must be an integer >= 2, got {n!r}")
    wi = np.asarray(wi)
    if wi.shape[-1:] != (3,):
        raise ValueError(f"directional_albedo: wi must have shape (..., 3), got {wi.shape}")
    wi = as_directions(wi, "directional_albedo wi", dtype=np.float64)
    lead = wi.shape[:-1]
    flat = wi.reshape(-1, 3)
    nan = np.isnan(flat).any(axis=-1)
    above = flat[:, 2] > 0  # NaN compares False
    # Only directions strictly above the horizon are integrated: no quadrature is set up
    # around a direction at or below the surface (albedo 0) or a NaN one (albedo NaN).
    pole = np.array([0.0, 0.0, 1.0])
    result = np.zeros((len(flat),) + np.shape(model.eval(pole, pole)))  # (W,) or (W, C)
    result[nan] = np.nan
    todo = flat[above]
    if len(todo):
        result[above] = np.concatenate([_albedo_batch(model, todo[i : i + _BATCH], int(n))
                                        for i in range(0, len(todo), _BATCH)])
    return result.reshape(lead + result.shape[1:])


def _panel_edges(cos_i: np.ndarray, alpha_max: float, half_space: bool) -> np.ndarray:
    """Panel edges in α (W, P+1): doubling widths plus the breaks where the integrand kinks."""
    base = [0.0]
    w = FINEST_PANEL_RAD
    while w < alpha_max:
        base.append(w)
        w *= 2.0
    base.append(alpha_max)
    theta_i = np.arccos(as_cosines(cos_i, "directional_albedo: cos(theta_i)"))
    if half_space:  # rings start / stop crossing the horizon at α = (π/2 ∓ θi)/2
        breaks = [np.pi / 4 - theta_i / 2, np.pi / 4 + theta_i / 2]
    else:  # ... at α = π/2 ∓ θi; and max(r·ωo, 0) kinks at α = π/2
        breaks = [np.full_like(theta_i, np.pi / 2), np.pi / 2 - theta_i, np.pi / 2 + theta_i]
    breaks = np.clip(np.stack(breaks, axis=-1), 0.0, alpha_max)
    edges = np.concatenate([np.broadcast_to(base, (len(cos_i), len(base))), breaks], axis=-1)
    return np.sort(edges, axis=-1)


def _albedo_batch(model: Any, wi: np.ndarray, n: int) -> np.ndarray:
    x, w = np.polynomial.legendre.leggauss(n)
    xb, wb = np.polynomial.legendre.leggauss(2 * n)
    half_space = getattr(model, "albedo_space", "mirror") == "half"
    if half_space:  # polar coordinates of h around n; ωo = 2(ωi·h)h − ωi
        c = np.broadcast_to(np.array([0.0, 0.0, 1.0]), wi.shape)
        azimuth = np.arctan2(wi[:, 1], wi[:, 0])
        t = np.stack([np.cos(azimuth), np.sin(azimuth), np.zeros_like(azimuth)], axis=-1)
        alpha_max = np.pi / 2
    else:  # polar coordinates of ωo around the mirror direction r
        c = np.asarray(wi, dtype=float) * np.array([-1.0, -1.0, 1.0])
        sin_c = np.hypot(c[:, 0], c[:, 1])
        has_plane = sin_c > 1e-12  # t: in the plane of c and n, orthogonal to c
        t_plane = (np.array([0.0, 0.0, 1.0]) - c[:, 2:3] * c) / np.where(has_plane, sin_c, 1.0)[:, None]
        t = np.where(has_plane[:, None], t_plane, np.array([1.0, 0.0, 0.0]))
        alpha_max = np.pi
    b = np.cross(c, t)
    cos_i = wi[:, 2]
    sin_i = np.hypot(wi[:, 0], wi[:, 1])

    edges = _panel_edges(cos_i, alpha_max, half_space)  # (W, P+1)
    lo, hi = edges[:, :-1, None], edges[:, 1:, None]
    alpha = (0.5 * (hi - lo) * x + 0.5 * (hi + lo)).reshape(len(wi), -1)  # (W, A)
    w_alpha = (0.5 * (hi - lo) * w).reshape(len(wi), -1) * np.sin(alpha)
    ca, sa = np.cos(alpha), np.sin(alpha)
    # The horizon z(ωo) = 0 cuts each ring in one arc |β| < β_max, where cos β > num/den:
    if half_space:  # z(ωo) = 2(ωi·h) cos α − cos θi, ωi·h = sin θi sin α cos β + cos θi cos α
        num, den = -cos_i[:, None] * np.cos(2 * alpha), sin_i[:, None] * np.sin(2 * alpha)
    else:  # z(ωo) = cos α cos θi + sin α cos β sin θi   (c_z = cos θi, t_z = sin θi)
        num, den = -ca * cos_i[:, None], sa * sin_i[:, None]
    tilted = np.abs(den) > 1e-300
    # num/den is not a rounded cosine: |num/den| > 1 says the whole ring lies above (β_max = π)
    # or below (β_max = 0) the horizon, so this clip is the arc's definition, not a clamp.
    beta_max = np.where(
        tilted,
        np.arccos(np.clip(num / np.where(tilted, den, 1.0), -1.0, 1.0)),
        np.where(num < 0, np.pi, 0.0),
    )  # (W, A)
    beta = beta_max[..., None] * xb  # (W, A, B)
    w_beta = beta_max[..., None] * wb
    ring = np.cos(beta)[..., None] * t[:, None, None, :] + np.sin(beta)[..., None] * b[:, None, None, :]
    v = ca[..., None, None] * c[:, None, None, :] + sa[..., None, None] * ring
    v /= np.linalg.norm(v, axis=-1, keepdims=True)
    if half_space:
        ih = np.einsum("wi,wabi->wab", wi, v)
        wo = 2.0 * ih[..., None] * v - wi[:, None, None, :]
        wo /= np.linalg.norm(wo, axis=-1, keepdims=True)
        jacobian = 4.0 * np.clip(ih, 0.0, None)  # dωo = 4 (ωi·h) dωh
    else:
        wo, jacobian = v, 1.0
    f = model.eval(wi[:, None, None, :], wo)
    weight = w_alpha[..., None] * w_beta * np.clip(wo[..., 2], 0.0, None) * jacobian  # (W, A, B)
    if f.ndim == weight.ndim + 1:
        weight = weight[..., None]
    return (f * weight).sum(axis=(1, 2))
