"""The adaptive design's model of the data: the fit of the lobe, the warp it gives, the
reconstruction and the regions' error estimate (:mod:`acquisition.designs.adaptive_stages` describes how
they decide the stages; its module notes are the reference for everything here).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

log = logging.getLogger("acquisition.designs.adaptive_stages")

#: At most this many samples go into a stage's Cook–Torrance fit (taken evenly).
FIT_MAX_SAMPLES = 3000
#: Nodes of the warp's tabulated CDF over θh ∈ [0, π/2].
_WARP_NODES = 4097
#: Sub-points per region axis for its measure Ω_c (midpoint rule), by the regions' dimension
#: (4-D regions of an anisotropic sample: fewer, or the sub-grid runs into millions of points).
_MEASURE_SUB = {3: 6, 4: 4}
#: Regions of the refinement: cells in (u, θd, φd) — φd over [0°, 180°) with reciprocity,
#: twice the cells over [0°, 360°) without; an anisotropic sample also :data:`REGION_PHI_H` in φh.
REGION_STEPS = (8, 6, 4)
REGION_PHI_H = 4


# -- the fit and the warp ------------------------------------------------------------------------
def valid_samples(samples):
    f = np.asarray(samples.brdf.f_r, dtype=np.float64)
    if f.ndim == 2:
        f = f.mean(axis=1)
    ok = np.asarray(samples.brdf.valid, dtype=bool) & np.isfinite(f)
    return ok, f


def sample_directions(phi_i, theta_i, phi_o, theta_o):
    from processing.geometry import spherical_to_vector

    wi = spherical_to_vector(np.radians(theta_i), np.radians(phi_i))
    wo = spherical_to_vector(np.radians(theta_o), np.radians(phi_o))
    return wi, wo


def fit_lobe(samples) -> dict | None:
    """kd, ks, roughness, ior of a one-channel Cook–Torrance fitted to the valid samples (at
    most :data:`FIT_MAX_SAMPLES`, taken evenly); None — logged — when there are too few, or
    the fit fails or gives non-finite or degenerate parameters (module notes)."""
    from processing.fit import fit_cook_torrance

    ok, f = valid_samples(samples)
    idx = np.flatnonzero(ok)
    if len(idx) < 16 or not np.any(f[idx] > 0):
        log.warning("adaptive: %d valid samples, too few (or all zero) to fit Cook–Torrance; no lobe this stage",
                    len(idx))
        return None
    take = idx[np.unique(np.linspace(0, len(idx) - 1, min(len(idx), FIT_MAX_SAMPLES)).round().astype(np.int64))]
    wi, wo = sample_directions(samples.phi_i[take], samples.theta_i[take], samples.phi_o[take], samples.theta_o[take])
    try:
        result = fit_cook_torrance(wi, wo, f[take], weighting="solid-angle")
    except (ValueError, ArithmeticError, np.linalg.LinAlgError, RuntimeError) as exc:
        log.warning("adaptive: the Cook–Torrance fit failed (%s); no lobe this stage (√θh warp, no prior)", exc)
        return None
    params = {k: float(np.ravel(np.real(result.params[k]))[0]) for k in ("kd", "ks", "roughness", "ior")}
    if not all(math.isfinite(v) for v in params.values()) or params["ks"] <= 0:
        log.warning("adaptive: the Cook–Torrance fit gave %s; no lobe this stage (√θh warp, no prior)", params)
        return None
    params["residual_rms"] = float(result.residual_rms)
    # to DECISION_DIGITS: a resume on a machine whose BLAS rounds differently (threads) still
    # places the next stage where the uninterrupted run would, barring a value on a rounding edge
    return {k: round_significant(v) for k, v in params.items()}


#: Significant digits the decisions see of the fit and of the regions' error masses.
DECISION_DIGITS = 6


def round_significant(x, digits: int = DECISION_DIGITS):
    """``x`` (a float or an array) to ``digits`` significant digits (0 and non-finite kept)."""
    a = np.asarray(x, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        e = np.where(np.isfinite(a) & (a != 0), np.floor(np.log10(np.abs(np.where(a != 0, a, 1.0)))), 0.0)
    scale = 10.0 ** (digits - 1 - e)
    out = np.where(np.isfinite(a) & (a != 0), np.round(a * scale) / scale, a)
    return float(out) if np.ndim(x) == 0 else out


def _model(fit: dict):
    from processing.models import CookTorrance

    return CookTorrance(fit["kd"], fit["ks"], fit["roughness"], fit["ior"])  # fit_cook_torrance's defaults


class LobeWarp:
    """u(θh) [rad → [0, 1]]: the CDF of the θh density of the placements (module notes),
    tabulated; callable (the ``warp`` of :class:`processing.scattered.ScatteredBRDF`) and
    invertible (:meth:`inverse`: u → θh, the quantiles)."""

    def __init__(self, roughness: float | None, lobe_weight: float):
        th = np.linspace(0.0, np.pi / 2, _WARP_NODES)
        floor = np.sqrt(th / (np.pi / 2))
        alpha = 0.0 if roughness is None else float(lobe_weight)
        if roughness is not None and alpha > 0:
            m = float(roughness)
            c = np.cos(th)
            with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
                d = np.exp(-(np.tan(th) / m) ** 2) / (np.pi * m * m * c**4)
            pdf = np.where(np.isfinite(d), d, 0.0) * c * np.sin(th)
            cdf = np.concatenate([[0.0], np.cumsum(0.5 * (pdf[1:] + pdf[:-1]) * np.diff(th))])
            if not cdf[-1] > 0:
                alpha, lobe = 0.0, floor
            else:
                lobe = cdf / cdf[-1]
        else:
            lobe = floor
        self.theta_h = th
        self.u = alpha * lobe + (1.0 - alpha) * floor
        self.u[-1] = 1.0
        self.roughness, self.lobe_weight = roughness, alpha

    def __call__(self, theta_h):
        return np.interp(np.asarray(theta_h, dtype=np.float64), self.theta_h, self.u)

    def inverse(self, u):
        return np.interp(np.asarray(u, dtype=np.float64), self.u, self.theta_h)

    def __repr__(self) -> str:
        return f"LobeWarp(roughness={self.roughness!r}, lobe_weight={self.lobe_weight:g})"


def lobe_warp(fit: dict | None, lobe_weight: float) -> LobeWarp:
    """The warp of a fit (None: MERL's √θh)."""
    return LobeWarp(None if fit is None else fit["roughness"], lobe_weight)


def reconstruct(campaign, samples, fit: dict | None, warp: LobeWarp):
    """:class:`processing.scattered.ScatteredBRDF` of the valid samples: the lobe's warp and,
    with ``prior = "cook-torrance"`` and a fit, the fitted model as the ratio's prior."""
    from processing.scattered import ScatteredBRDF

    ok, f = valid_samples(samples)
    prior = _model(fit) if (fit is not None and campaign.design.prior == "cook-torrance") else None
    return ScatteredBRDF.from_samples(samples.phi_i[ok], samples.theta_i[ok], samples.phi_o[ok], samples.theta_o[ok],
                                      f[ok], isotropic=campaign.isotropic, reciprocal=campaign.reciprocal, prior=prior,
                                      warp=warp, max_zenith_deg=campaign.grid.max_zenith_deg)


# -- regions ---------------------------------------------------------------------------------------
def _region_shape(campaign) -> tuple[int, ...]:
    nu, nd, np_ = REGION_STEPS
    shape = (nu, nd, np_ if campaign.reciprocal else 2 * np_)
    return shape if campaign.isotropic else shape + (REGION_PHI_H,)


def _phi_d_span(campaign) -> float:
    return np.pi if campaign.reciprocal else 2 * np.pi


def from_unit(campaign, warp: LobeWarp, x):
    """(θh, φh, θd, φd) [rad] of points x (n, d) of the unit cube: u, θd/90°, φd/span[, φh/360°]."""
    th = warp.inverse(x[:, 0])
    td = x[:, 1] * (np.pi / 2)
    pd = x[:, 2] * _phi_d_span(campaign)
    ph = x[:, 3] * 2 * np.pi if x.shape[1] > 3 else np.zeros(len(x))
    return th, ph, td, pd


def _to_unit(campaign, warp: LobeWarp, phi_i, theta_i, phi_o, theta_o):
    """Samples' points in the unit cube of :func:`from_unit`."""
    from processing.geometry import half_diff_angles

    wi, wo = sample_directions(phi_i, theta_i, phi_o, theta_o)
    th, ph, td, pd = (np.asarray(a, dtype=np.float64) for a in half_diff_angles(wi, wo))
    cols = [warp(th), np.clip(td / (np.pi / 2), 0, 1), np.mod(pd, _phi_d_span(campaign)) / _phi_d_span(campaign)]
    if not campaign.isotropic:
        cols.append(np.mod(ph, 2 * np.pi) / (2 * np.pi))
    return np.clip(np.stack(cols, axis=1), 0.0, 1.0 - 1e-12)


def structural_codes(campaign, th, ph, td, pd):
    """(φi, θi, φo, θo) [deg] of half/difference angles and their structural codes
    (:data:`acquisition.designs.STRUCTURAL_REASONS`: 1 below the horizon, 2 beyond the limit)."""
    from drivers.kinematics import wrap_deg
    from processing.geometry import half_diff_to_directions, vector_to_spherical

    wi, wo = half_diff_to_directions(th, ph, td, pd)
    ti, pi_ = (np.degrees(a) for a in vector_to_spherical(wi))
    to, po = (np.degrees(a) for a in vector_to_spherical(wo))
    code = np.zeros(len(th), dtype=np.int8)
    limit = float(campaign.grid.max_zenith_deg) + 1e-9
    code[(ti > limit) | (to > limit)] = 2
    code[(wi[..., 2] <= 0) | (wo[..., 2] <= 0)] = 1
    return wrap_deg(pi_), ti, wrap_deg(po), to, code


@dataclass(frozen=True)
class RegionEstimate:
    """The data's error estimate per region (module notes): error mass E (shape of the
    regions), signal mass F, sample counts n, and the global estimates: ``regions``
    √(ΣE/ΣF), ``loo`` the plain cos²θi-weighted LOO estimate of the samples."""

    E: np.ndarray
    F: np.ndarray
    n: np.ndarray
    measure: np.ndarray
    valid: np.ndarray  # the fraction of each region that is not structurally empty
    regions: float
    loo: float


def _measures(campaign, warp: LobeWarp, shape) -> tuple[np.ndarray, np.ndarray]:
    """Ω_c, each region's measure in dωi dωo (valid part only), by the midpoint rule on
    :data:`_MEASURE_SUB` sub-points per axis (dωi dωo = 4 cos θd dωh dωd), and the fraction
    of its sub-points that are not structurally empty."""
    d = len(shape)
    s = _MEASURE_SUB[d]
    grids = [((np.arange(n * s) + 0.5) / (n * s)) for n in shape]
    mesh = np.meshgrid(*grids, indexing="ij")
    x = np.stack([m.ravel() for m in mesh], axis=1)
    th, ph, td, pd = from_unit(campaign, warp, x)
    *_, code = structural_codes(campaign, th, ph, td, pd)
    # dθh/du from the tabulated warp
    du = 1e-4
    dth = (warp.inverse(np.clip(x[:, 0] + du, 0, 1)) - warp.inverse(np.clip(x[:, 0] - du, 0, 1))) / \
          (np.clip(x[:, 0] + du, 0, 1) - np.clip(x[:, 0] - du, 0, 1))
    jac = 4 * np.cos(td) * np.sin(td) * np.sin(th) * dth
    jac = np.where(code == 0, jac, 0.0)
    split = [n for k in shape for n in (k, s)]
    axes = tuple(range(1, 2 * d, 2))
    return (jac.reshape(split).sum(axis=axes) / s**d, (code == 0).reshape(split).mean(axis=axes))


def region_estimate(campaign, samples, warp: LobeWarp, recon) -> RegionEstimate:
    """Aggregate the reconstruction's LOO residuals over the regions (module notes)."""
    ok, f = valid_samples(samples)
    sigma = np.asarray(samples.brdf.sigma, dtype=np.float64)
    if sigma.ndim == 2:
        sigma = sigma.mean(axis=1)
    sigma = np.where(np.isfinite(sigma), sigma, 0.0)[ok]
    f = f[ok]
    r = np.asarray(recon.loo_residuals(), dtype=np.float64)
    w = np.cos(np.radians(samples.theta_i[ok])) ** 2
    shape = _region_shape(campaign)
    x = _to_unit(campaign, warp, samples.phi_i[ok], samples.theta_i[ok], samples.phi_o[ok], samples.theta_o[ok])
    cell = np.ravel_multi_index(tuple(np.minimum((x[:, k] * n).astype(np.int64), n - 1) for k, n in enumerate(shape)),
                                shape)
    have = np.isfinite(r)
    e2 = np.where(have, np.maximum(r**2 - sigma**2, 0.0), 0.0) * w
    size = int(np.prod(shape))
    n = np.bincount(cell[have], minlength=size).astype(np.float64)
    se = np.bincount(cell[have], weights=e2[have], minlength=size)
    sf = np.bincount(cell[have], weights=(w * f**2)[have], minlength=size)
    measure, valid = (a.ravel() for a in _measures(campaign, warp, shape))
    occupied = n > 0
    E = np.zeros(size)
    F = np.zeros(size)
    E[occupied] = measure[occupied] * se[occupied] / n[occupied]
    F[occupied] = measure[occupied] * sf[occupied] / n[occupied]
    empty = ~occupied & (measure > 0)
    if occupied.any():  # an unvisited region: the mean density of the visited ones (its error is unknown)
        m_occ = measure[occupied].sum()
        E[empty] = measure[empty] * E[occupied].sum() / m_occ
        F[empty] = measure[empty] * F[occupied].sum() / m_occ
    total_f = F.sum()
    regions = math.sqrt(E.sum() / total_f) if total_f > 0 else math.inf
    return RegionEstimate(E.reshape(shape), F.reshape(shape), n.reshape(shape), measure.reshape(shape),
                          valid.reshape(shape), regions,
                          float(recon.error_estimate()))


def allocate(E: np.ndarray, n: np.ndarray, total: int, gamma: float) -> np.ndarray:
    """Integers a_c >= 0 summing to ``total``: water-filling of Σ E_c (n_c/(n_c + a_c))^γ
    (module notes), n_c taken as at least 1; the largest remainders round."""
    E, n = E.ravel(), np.maximum(n.ravel(), 1.0)
    if total <= 0 or not np.any(E > 0):
        return np.zeros(E.shape, dtype=np.int64)

    def alloc(log_k):
        return np.maximum(0.0, (np.exp(log_k) * E * n**gamma) ** (1.0 / (1.0 + gamma)) - n)

    lo, hi = -200.0, 200.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if alloc(mid).sum() < total:
            lo = mid
        else:
            hi = mid
    a = alloc(hi)
    a *= total / a.sum()
    base = np.floor(a).astype(np.int64)
    rest = total - int(base.sum())
    if rest > 0:
        order = np.lexsort((np.arange(len(a)), -(a - base)))
        base[order[:rest]] += 1
    return base
