"""Fitting analytic BRDF models (modified Phong, Cook–Torrance) to measured samples.

Metric. After Ngan, Durand & Matusik 2005 ("Experimental analysis of BRDF models", EGSR):
the cosine-weighted L2 distance E² = Σ_k w_k [(f(ωi_k, ωo_k) − f_ref,k) cos θi_k / σ_k]²,
minimized by ``scipy.optimize.least_squares`` on the residuals
r_k = √w_k · cos θi_k · (f − f_ref)_k / σ_k, one per sample and channel. cos θi weighs a
sample by what it adds to reflected radiance under uniform light, so grazing-light samples
(the least reliable) count less. w_k is the sample's quadrature weight in dωi dωo:

- ``weighting="grid"`` (default): w_k = sin θi_k sin θo_k, for samples on a uniform (θ, φ)
  grid over both hemispheres (dω = sin θ dθ dφ; the constant dθ dφ drops out);
- ``"solid-angle"``: w_k = 1, for samples uniform in solid angle;
- ``"none"``: plain L2, without the cos θi factor too (with ``sigma``: a classical χ² fit);
- an array (N,) of w_k >= 0: your own quadrature weights (cos θi is still applied).

Ngan et al. also leave out θ > 80°: filter the samples first if you want that. σ_k
(``sigma``) is the 1-σ noise of f_ref,k; 1 when not given.

Parametrization. kd, ks >= 0 enter f linearly and are fitted as they are. Lobe parameters
are fitted in coordinates where a step is a relative change, so stiff lobes are reachable:
the Phong exponent n ∈ [0, 1e5] as log(1 + n), the Cook–Torrance roughness m ∈ [1e-3, 1] as
log m; a dielectric ior (``fresnel`` "exact"/"schlick") linearly in [1.01, 5]; a
conductor's complex ior must be fixed. Start: a grid search over the lobe (30 log-spaced n
or m), kd and ks solved exactly (non-negative least squares) at each node. After the
optimizer, kd and ks are re-solved exactly at its lobe (trf only creeps up to a bound).

RGB, f (N, C): ``channels="shared-lobe"`` (default) fits kd, ks per channel and one lobe
(exponent or roughness, ior) for all — one material with its colour in its reflectances;
``"per-channel"`` runs C independent fits (the lobe may differ per channel).

Uncertainties, from the Jacobian J of the residuals in the fit coordinates at the solution
(M residuals, P free parameters), mapped to natural units by the transform's derivative:

- ``uncertainty="standard"``: s²·(JᵀJ)⁻¹, s² = Σ r²/(M − P). Right to first order only if
  all r_k share one variance (e.g. ``weighting="none"`` with the true ``sigma``: s² ≈ 1).
  With the cosine/grid weights and noise ∝ f (shot noise, calibration) it is off by an order
  of magnitude: z-scores of a 1 % noise Cook–Torrance fit on a grid spread ~9 for ks and m.
- ``uncertainty="sandwich"`` (default): (JᵀJ)⁻¹ (Jᵀ diag(r²) J) (JᵀJ)⁻¹ · M/(M − P), the
  heteroscedasticity-consistent estimate (White 1980, "HC1"): no noise model needed, equal
  to the standard one when the residuals do share a variance; needs M ≫ P.

If JᵀJ is singular (a singular value of J below 1e-10 of the largest): ``singular=True``,
pseudo-inverses, infinite uncertainty for the parameters in the null space (listed in
``undetermined``), a logged warning. A fit never returns NaN.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import numpy.typing as npt
from scipy.linalg import block_diag
from scipy.optimize import least_squares

from .geometry import as_directions
from .models import BRDF, CookTorrance, ModifiedPhong

#: Parameter values by name: arrays () or (C,).
Values = dict[str, np.ndarray]
#: Builds the model from its parameter values.
Factory = Callable[[Values], BRDF]

log = logging.getLogger(__name__)

__all__ = ["FitResult", "fit_modified_phong", "fit_cook_torrance", "WEIGHTINGS", "CHANNEL_MODES", "UNCERTAINTY_METHODS"]

WEIGHTINGS = ("grid", "solid-angle", "none")
CHANNEL_MODES = ("shared-lobe", "per-channel")
UNCERTAINTY_METHODS = ("sandwich", "standard")

#: Singular values of J below this fraction of the largest count as zero: far above the
#: ~1e-8 relative noise of a finite-difference Jacobian squared, far below the conditioning
#: of any fit that determines its parameters.
SINGULAR_RTOL = 1e-10

#: Fit bounds of the lobe parameters (natural units).
EXPONENT_RANGE = (0.0, 1e5)
ROUGHNESS_RANGE = (1e-3, 1.0)
IOR_RANGE = (1.01, 5.0)

#: Lobe values of the initial grid search.
_EXPONENT_GRID = np.concatenate([[0.0], np.geomspace(1.0, EXPONENT_RANGE[1], 29)])
_ROUGHNESS_GRID = np.geomspace(*ROUGHNESS_RANGE, 30)
_IOR_START = 1.5

# transform name -> (to fit coordinate, from fit coordinate, d natural / d coordinate)
_TRANSFORMS: dict[str, tuple[Callable, Callable, Callable]] = {
    "linear": (lambda p: p, lambda x: x, lambda p: np.ones_like(p)),
    "log": (np.log, np.exp, lambda p: p),
    "log1p": (np.log1p, np.expm1, lambda p: 1.0 + p),
}


@dataclass(frozen=True)
class _Param:
    name: str
    linear: bool  # kd, ks: per channel, enter f linearly
    transform: str
    low: float
    high: float
    grid: np.ndarray | None = None  # initial-search values of a lobe parameter


@dataclass(frozen=True)
class FitResult:
    """Outcome of a BRDF fit.

    Attributes
    ----------
    model : BRDF
        The fitted model (fixed parameters included).
    params, uncertainties : dict of str -> ndarray () or (C,)
        Every parameter and its 1-σ uncertainty (0 if fixed, inf if ``undetermined``).
    free : tuple of str
        The fitted coordinates in the order of ``covariance``, e.g. "kd[0]", "exponent".
    covariance : ndarray (P, P)
        Of the free parameters, natural units; finite (the determined subspace if ``singular``).
    singular : bool
        JᵀJ was singular: some parameter combination is not determined.
    undetermined, at_bounds : tuple of str
        Free parameters in the null space of J; free parameters that ended on a bound.
    residual_rms, cost : float
        √(mean r²) over the M residuals (units of f·cos θi·√w/σ); ½ Σ r².
    n_samples, dof : int
        Samples used (those at or below the horizon are dropped); M − P.
    success, message, nfev
        The optimizer's convergence flag, message and number of residual evaluations.
    """

    model: BRDF
    params: dict[str, np.ndarray]
    uncertainties: dict[str, np.ndarray]
    free: tuple[str, ...]
    covariance: np.ndarray
    singular: bool
    undetermined: tuple[str, ...]
    at_bounds: tuple[str, ...]
    residual_rms: float
    cost: float
    n_samples: int
    dof: int
    success: bool
    message: str
    nfev: int


def fit_modified_phong(wi: npt.ArrayLike, wo: npt.ArrayLike, f: npt.ArrayLike, *, sigma: npt.ArrayLike | None = None,
                       weighting: str | npt.ArrayLike = "grid", fixed: Mapping[str, Any] | None = None,
                       initial: Mapping[str, Any] | None = None, channels: str = "shared-lobe",
                       uncertainty: str = "sandwich") -> FitResult:
    """Fit :class:`~processing.models.ModifiedPhong` (kd, ks, exponent) to samples.

    Parameters
    ----------
    wi, wo : array_like (N, 3)
        Unit light and view directions (local frame, pointing away from the surface).
    f : array_like (N,) or (N, C)
        Measured f_r [1/sr]; a trailing axis holds colour channels.
    sigma : array_like, optional
        1-σ noise of ``f`` [1/sr], broadcastable to its shape; > 0.
    weighting : {"grid", "solid-angle", "none"} or array_like (N,)
        Quadrature weights of the metric (module notes).
    fixed : mapping, optional
        Parameters held at a value, e.g. ``{"kd": 0.0}``; shape () or (C,).
    initial : mapping, optional
        Starting values that replace the grid search for the parameters given.
    channels : {"shared-lobe", "per-channel"}
        How RGB data are fitted (module notes).
    uncertainty : {"sandwich", "standard"}
        How the covariance is estimated (module notes).

    Returns
    -------
    FitResult
    """
    params = (
        _Param("kd", True, "linear", 0.0, np.inf),
        _Param("ks", True, "linear", 0.0, np.inf),
        _Param("exponent", False, "log1p", *EXPONENT_RANGE, grid=_EXPONENT_GRID),
    )
    return _fit("ModifiedPhong", params, lambda v: ModifiedPhong(v["kd"], v["ks"], v["exponent"]),
                wi, wo, f, sigma, weighting, fixed, initial, channels, uncertainty)


def fit_cook_torrance(wi: npt.ArrayLike, wo: npt.ArrayLike, f: npt.ArrayLike, *, sigma: npt.ArrayLike | None = None,
                      weighting: str | npt.ArrayLike = "grid", fixed: Mapping[str, Any] | None = None,
                      initial: Mapping[str, Any] | None = None, channels: str = "shared-lobe",
                      uncertainty: str = "sandwich", distribution: str = "beckmann", fresnel: str = "exact",
                      geometry: str = "v-cavity") -> FitResult:
    """Fit :class:`~processing.models.CookTorrance` (kd, ks, roughness, ior) to samples.

    Parameters are those of :func:`fit_modified_phong`, plus the model's options
    ``distribution``, ``fresnel`` and ``geometry``. For ``fresnel="conductor"`` the complex
    index must be given in ``fixed`` (``{"ior": 0.2 + 3j}``, or one per channel).
    Fitting the dielectric ior together with ks is well posed only with samples whose
    Fresnel factor varies (grazing half-vector angles); fix it when it is known.
    """
    for key, value, allowed in (("distribution", distribution, CookTorrance.DISTRIBUTIONS),
                                ("fresnel", fresnel, CookTorrance.FRESNELS),
                                ("geometry", geometry, CookTorrance.GEOMETRIES)):
        if value not in allowed:
            raise ValueError(f"fit_cook_torrance: {key} must be one of {', '.join(allowed)}; got {value!r}")
    if fresnel == "conductor" and "ior" not in (fixed or {}):
        raise ValueError("fit_cook_torrance: fresnel='conductor' needs the complex ior in fixed "
                         "(e.g. fixed={'ior': 0.2 + 3j})")
    params = (
        _Param("kd", True, "linear", 0.0, np.inf),
        _Param("ks", True, "linear", 0.0, np.inf),
        _Param("roughness", False, "log", *ROUGHNESS_RANGE, grid=_ROUGHNESS_GRID),
        _Param("ior", False, "linear", *IOR_RANGE),
    )

    def factory(v: Values) -> BRDF:
        return CookTorrance(v["kd"], v["ks"], v["roughness"], v["ior"], distribution=distribution,
                            fresnel=fresnel, geometry=geometry)

    return _fit("CookTorrance", params, factory, wi, wo, f, sigma, weighting, fixed, initial, channels, uncertainty)


# --------------------------------------------------------------------------- input checks


def _prepare(name: str, wi: npt.ArrayLike, wo: npt.ArrayLike, f: npt.ArrayLike, sigma: npt.ArrayLike | None,
             weighting: str | npt.ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int | None]:
    """Validated float64 arrays: wi, wo (N, 3), f (N, C'), weights W = w cos²θi / σ² (N, C')."""
    f = np.asarray(f, dtype=float)
    if f.ndim not in (1, 2) or f.shape[0] == 0:
        raise ValueError(f"{name}: f must have shape (N,) or (N, C) with N >= 1, got {f.shape}")
    n = f.shape[0]
    wi = np.asarray(wi, dtype=float)
    wo = np.asarray(wo, dtype=float)
    for key, w in (("wi", wi), ("wo", wo)):
        if w.shape != (n, 3):
            raise ValueError(f"{name}: {key} must have shape ({n}, 3) to match f, got {w.shape}")
        if not np.all(np.isfinite(w)):
            raise ValueError(f"{name}: {key} has {int((~np.isfinite(w)).any(axis=-1).sum())} non-finite direction(s)")
    wi = as_directions(wi, f"{name}: wi")
    wo = as_directions(wo, f"{name}: wo")
    if not np.all(np.isfinite(f)):
        raise ValueError(f"{name}: f has {int((~np.isfinite(f)).sum())} non-finite value(s); "
                         "drop or mask them before fitting")
    channels = None if f.ndim == 1 else f.shape[1]
    f2 = f.reshape(n, -1)
    if sigma is None:
        s = np.ones_like(f2)
    else:
        s = np.asarray(sigma, dtype=float)
        if s.ndim == 1 and f.ndim == 2 and s.shape[0] == n:
            s = s[:, None]  # one sigma per sample, shared by its channels
        try:
            s = np.broadcast_to(s, f.shape)
        except ValueError:
            raise ValueError(f"{name}: sigma of shape {np.shape(sigma)} "
                             f"does not broadcast to f's shape {f.shape}") from None
        if not np.all(np.isfinite(s) & (s > 0)):
            raise ValueError(f"{name}: sigma must be finite and > 0 everywhere")
        s = s.reshape(n, -1)
    cos_i, cos_o = wi[:, 2], wo[:, 2]
    if isinstance(weighting, str):
        if weighting not in WEIGHTINGS:
            raise ValueError(f"{name}: weighting must be one of {', '.join(WEIGHTINGS)} or an array of weights; "
                             f"got {weighting!r}")
        w = {"grid": lambda: np.hypot(wi[:, 0], wi[:, 1]) * np.hypot(wo[:, 0], wo[:, 1])
                             * cos_i**2,  # sin θi sin θo cos²θi
             "solid-angle": lambda: cos_i**2, "none": lambda: np.ones(n)}[weighting]()
    else:
        w = np.asarray(weighting, dtype=float)
        if w.shape != (n,) or not np.all(np.isfinite(w) & (w >= 0)):
            raise ValueError(f"{name}: a weighting array must have shape ({n},) with finite values >= 0, "
                             f"got shape {w.shape}")
        w = w * cos_i**2
    above = (cos_i > 0) & (cos_o > 0)
    if not above.all():
        log.info("%s: dropping %d of %d samples at or below the horizon", name, int((~above).sum()), n)
    W = w[:, None] / s**2
    return wi[above], wo[above], f2[above], W[above], channels


def _check_values(name: str, params: Sequence[_Param], given: Mapping[str, Any] | None, channels: int | None,
                  what: str) -> Values:
    out: Values = {}
    names = {p.name for p in params}
    for key, value in (given or {}).items():
        if key not in names:
            raise ValueError(f"{name}: {what} has unknown parameter {key!r} "
                             f"(parameters: {', '.join(p.name for p in params)})")
        arr = np.asarray(value)
        if arr.ndim > 1 or (arr.ndim == 1 and arr.shape[0] != (channels or 0)):
            raise ValueError(f"{name}: {what}[{key!r}] must be a scalar or have one value per channel ({channels}), "
                             f"got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name}: {what}[{key!r}] must be finite, got {arr.tolist()!r}")
        out[key] = arr
    return out


# --------------------------------------------------------------------------- the fit


def _fit(name: str, params: Sequence[_Param], factory: Factory, wi: npt.ArrayLike, wo: npt.ArrayLike, f: npt.ArrayLike,
         sigma: npt.ArrayLike | None, weighting: str | npt.ArrayLike, fixed: Mapping[str, Any] | None,
         initial: Mapping[str, Any] | None, channels: str, uncertainty: str) -> FitResult:
    fname = f"fit {name}"
    if channels not in CHANNEL_MODES:
        raise ValueError(f"{fname}: channels must be one of {', '.join(CHANNEL_MODES)}; got {channels!r}")
    if uncertainty not in UNCERTAINTY_METHODS:
        raise ValueError(f"{fname}: uncertainty must be one of {', '.join(UNCERTAINTY_METHODS)}; got {uncertainty!r}")
    wi, wo, f2, W, n_chan = _prepare(fname, wi, wo, f, sigma, weighting)
    fixed = _check_values(fname, params, fixed, n_chan, "fixed")
    initial = _check_values(fname, params, initial, n_chan, "initial")
    if channels == "shared-lobe" or n_chan is None:
        return _fit_group(fname, params, factory, wi, wo, f2, W, n_chan, fixed, initial, uncertainty)
    # per channel: C independent fits, assembled into one model with per-channel lobes
    parts = []
    for c in range(n_chan):
        pick = {k: (v[c] if v.ndim == 1 else v) for k, v in fixed.items()}
        start = {k: (v[c] if v.ndim == 1 else v) for k, v in initial.items()}
        parts.append(_fit_group(f"{fname} channel {c}", params, factory, wi, wo, f2[:, c:c + 1], W[:, c:c + 1],
                                None, pick, start, uncertainty))
    values = {p.name: np.array([r.params[p.name] for r in parts]) for p in params}
    sigmas = {p.name: np.array([r.uncertainties[p.name] for r in parts]) for p in params}
    free = tuple(f"{nm}[{c}]" for c, r in enumerate(parts) for nm in r.free)
    cov = block_diag(*[r.covariance for r in parts])
    m_total = sum(r.dof + len(r.free) for r in parts)
    cost = float(sum(r.cost for r in parts))
    return FitResult(
        model=factory(values), params=values, uncertainties=sigmas, free=free, covariance=cov,
        singular=any(r.singular for r in parts),
        undetermined=tuple(f"{nm}[{c}]" for c, r in enumerate(parts) for nm in r.undetermined),
        at_bounds=tuple(f"{nm}[{c}]" for c, r in enumerate(parts) for nm in r.at_bounds),
        residual_rms=float(np.sqrt(2.0 * cost / m_total)), cost=cost, n_samples=parts[0].n_samples,
        dof=sum(r.dof for r in parts), success=all(r.success for r in parts),
        message="; ".join(f"channel {c}: {r.message}" for c, r in enumerate(parts)), nfev=sum(r.nfev for r in parts),
    )


def _fit_group(fname: str, params: Sequence[_Param], factory: Factory, wi: np.ndarray, wo: np.ndarray, f2: np.ndarray,
               W: np.ndarray, n_chan: int | None, fixed: Values, initial: Values, uncertainty: str) -> FitResult:
    """One least-squares problem: f2, W (N, C'); linear parameters per channel if n_chan."""
    n, cc = f2.shape
    # free coordinates: (parameter, channel index or None)
    slots: list[tuple[_Param, int | None]] = []
    for p in params:
        if p.name in fixed:
            continue
        if p.linear and n_chan is not None:
            slots += [(p, c) for c in range(n_chan)]
        else:
            slots.append((p, None))
    n_free, m = len(slots), n * cc
    if n_free == 0:
        raise ValueError(f"{fname}: every parameter is fixed; nothing to fit")
    if m <= n_free:
        raise ValueError(f"{fname}: {n} usable sample(s) × {cc} channel(s) = {m} residuals "
                         f"cannot determine {n_free} parameters; need more samples above the horizon")
    sqrt_w = np.sqrt(W)
    start = _initial_values(params, factory, wi, wo, f2, W, n_chan, fixed, initial)

    def values_of(x: np.ndarray) -> Values:
        v = dict(fixed)
        for p in params:
            if p.name not in fixed and p.linear and n_chan is not None:
                v[p.name] = np.zeros(n_chan)
        for (p, c), xk in zip(slots, x):
            val = _TRANSFORMS[p.transform][1](xk)
            if c is None:
                v[p.name] = np.asarray(val)
            else:
                v[p.name][c] = val
        return v

    def residuals(x: np.ndarray) -> np.ndarray:
        model = factory(values_of(x))
        return (sqrt_w * (model.eval(wi, wo).reshape(n, cc) - f2)).ravel()

    to_x = [_TRANSFORMS[p.transform][0] for p, _ in slots]
    lo = np.array([to_x[k](p.low) if np.isfinite(p.low) else -np.inf for k, (p, _) in enumerate(slots)])
    hi = np.array([to_x[k](p.high) if np.isfinite(p.high) else np.inf for k, (p, _) in enumerate(slots)])
    x0 = np.array([to_x[k](np.clip(float(start[p.name] if c is None else np.broadcast_to(start[p.name], (cc,))[c]),
                                   p.low, p.high)) for k, (p, c) in enumerate(slots)])
    res = least_squares(residuals, x0, bounds=(lo, hi), method="trf", x_scale="jac",
                        ftol=1e-12, xtol=1e-12, gtol=1e-12, max_nfev=200 * (n_free + 1))
    # trf keeps iterates strictly inside the box; a coordinate that ended on a bound is put on it
    x = np.where(res.active_mask < 0, lo, np.where(res.active_mask > 0, hi, res.x))
    x, resid = _polish_linear(params, factory, wi, wo, f2, W, fixed, slots, x, values_of, residuals, res.fun)
    values = values_of(x)
    names = tuple(p.name if c is None else f"{p.name}[{c}]" for p, c in slots)
    cov, singular, undetermined = _covariance(_jacobian(residuals, x, resid, lo, hi), resid, uncertainty)
    deriv = np.array([_TRANSFORMS[p.transform][2](_TRANSFORMS[p.transform][1](xk)) for (p, _), xk in zip(slots, x)])
    cov_nat = cov * np.outer(deriv, deriv)
    var = np.diag(cov_nat).copy()
    var[list(undetermined)] = np.inf
    if singular:
        log.warning("%s: JᵀJ is singular; %s not determined by the data (n = %d samples)", fname,
                    ", ".join(names[k] for k in undetermined), n)
    uncert = {p.name: np.zeros(np.shape(values[p.name])) for p in params}
    for k, (p, c) in enumerate(slots):
        if c is None:
            uncert[p.name] = np.asarray(np.sqrt(var[k]))
        else:
            uncert[p.name][c] = np.sqrt(var[k])
    at_bounds = tuple(names[k] for k in range(n_free) if x[k] <= lo[k] or x[k] >= hi[k])
    cost = 0.5 * float(resid @ resid)
    return FitResult(
        model=factory(values), params={k: np.asarray(v) for k, v in values.items()}, uncertainties=uncert, free=names,
        covariance=cov_nat, singular=singular, undetermined=tuple(names[k] for k in undetermined), at_bounds=at_bounds,
        residual_rms=float(np.sqrt(2.0 * cost / m)), cost=cost, n_samples=n, dof=m - n_free,
        success=bool(res.success), message=str(res.message), nfev=int(res.nfev),
    )


def _polish_linear(params: Sequence[_Param], factory: Factory, wi: np.ndarray, wo: np.ndarray, f2: np.ndarray,
                   W: np.ndarray, fixed: Values, slots: Sequence[tuple[_Param, int | None]], x: np.ndarray,
                   values_of: Callable[[np.ndarray], Values], residuals: Callable[[np.ndarray], np.ndarray],
                   resid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Re-solve the free kd, ks exactly (NNLS) at the fitted lobe.

    trf approaches a bound only asymptotically (kd = 6e-8 for a purely specular sample);
    the exact solve puts it on 0 and can only lower the cost. Returns (x, residuals).
    """
    if not any(p.linear for p, _ in slots):
        return x, resid
    values = values_of(x)
    nodes = {p.name: np.array([float(values[p.name])]) for p, _ in slots if not p.linear}
    fixed_linear = {k: v for k, v in fixed.items() if k in ("kd", "ks")}
    kd, ks, _ = _linear_fit(params, factory, wi, wo, f2, W, fixed, fixed_linear, nodes)
    solved = {"kd": kd[0], "ks": ks[0]}
    x_new = np.array([solved[p.name][c if c is not None else 0] if p.linear else xk for (p, c), xk in zip(slots, x)])
    r_new = residuals(x_new)
    if r_new @ r_new <= resid @ resid:
        return x_new, r_new
    return x, resid


def _jacobian(residuals: Callable[[np.ndarray], np.ndarray], x: np.ndarray, r0: np.ndarray, lo: np.ndarray,
              hi: np.ndarray) -> np.ndarray:
    """J at the final x (least_squares' own is at its last iterate, before the polish):
    forward differences, stepping into the box where a bound is near (1e-8 relative error)."""
    cols = []
    for k in range(len(x)):
        h = np.sqrt(np.finfo(float).eps) * max(1.0, abs(x[k]))
        h = h if x[k] + h <= hi[k] else -h
        step = x.copy()
        step[k] += h
        cols.append((residuals(step) - r0) / h)
    return np.stack(cols, axis=1)


def _covariance(jac: np.ndarray, resid: np.ndarray, method: str) -> tuple[np.ndarray, bool, list[int]]:
    """Covariance in fit coordinates by SVD of J, and the null-space coordinates.

    "standard": s²·(JᵀJ)⁻¹; "sandwich": (JᵀJ)⁻¹ (Jᵀ diag(r²) J) (JᵀJ)⁻¹ · M/(M − P).
    Pseudo-inverses where J is rank-deficient.
    """
    m, p = jac.shape
    _, s, vt = np.linalg.svd(jac, full_matrices=False)
    keep = s > SINGULAR_RTOL * s[0] if s[0] > 0 else np.zeros_like(s, dtype=bool)
    inv = np.where(keep, 1.0 / np.where(keep, s, 1.0) ** 2, 0.0)
    pinv_jtj = (vt.T * inv) @ vt
    if method == "standard":
        cov = pinv_jtj * (float(resid @ resid) / (m - p))
    else:
        a = jac @ pinv_jtj  # (M, P)
        cov = (a.T @ (a * (resid**2)[:, None])) * (m / (m - p))
    null = vt[~keep]
    undetermined = [k for k in range(p) if null.size and np.max(np.abs(null[:, k])) > 1e-6]
    return cov, bool((~keep).any()), undetermined


def _initial_values(params: Sequence[_Param], factory: Factory, wi: np.ndarray, wo: np.ndarray, f2: np.ndarray,
                    W: np.ndarray, n_chan: int | None, fixed: Values, initial: Values) -> Values:
    """Grid search over the free lobe parameters, kd and ks solved exactly at each node."""
    start = {p.name: initial[p.name] for p in params if p.name in initial}
    grids = {}
    for p in params:
        if p.linear or p.name in fixed:
            continue
        if p.name in initial:
            grids[p.name] = np.atleast_1d(np.asarray(initial[p.name], dtype=float))[:1]
        elif p.grid is not None:
            grids[p.name] = p.grid
        else:
            grids[p.name] = np.array([_IOR_START])
    mesh = np.meshgrid(*grids.values(), indexing="ij") if grids else []
    nodes = {k: g.ravel() for k, g in zip(grids, mesh)}
    fixed_linear = {k: v for k, v in fixed.items() if k in ("kd", "ks")}
    fixed_linear.update({k: v for k, v in initial.items() if k in ("kd", "ks") and k not in fixed})
    kd, ks, cost = _linear_fit(params, factory, wi, wo, f2, W, fixed, fixed_linear, nodes)
    g = int(np.argmin(cost.sum(axis=1)))  # shared lobe: the best node over all channels
    for name, arr in (("kd", kd), ("ks", ks)):
        if name not in start and name not in fixed:
            start[name] = arr[g] if n_chan is not None else arr[g, 0]
    for k, v in nodes.items():
        start.setdefault(k, v[g])
    return start


def _linear_fit(params: Sequence[_Param], factory: Factory, wi: np.ndarray, wo: np.ndarray, f2: np.ndarray,
                W: np.ndarray, fixed: Values, fixed_linear: Values,
                nodes: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """kd, ks >= 0 minimizing the metric for each node of lobe values: (G, C') each, and the cost.

    f ≈ kd·(1/π) + ks·b(lobe), so for a given lobe the metric Σ W (f − f_ref)² is a quadratic
    in (kd, ks); its non-negative minimum is the interior solution or the best face solution.
    ``nodes`` maps each free lobe parameter to its G values; ``fixed_linear`` holds kd or ks
    values not to be solved for.
    """
    lobe = [p for p in params if not p.linear]
    n_nodes = len(next(iter(nodes.values()))) if nodes else 1
    n, cc = f2.shape
    # b_s: the lobe with ks = 1, kd = 0, per node (and per channel if a fixed lobe parameter is)
    per_channel_fixed = any(fixed[p.name].ndim == 1 for p in lobe if p.name in fixed)
    basis = []
    for c in range(cc if per_channel_fixed else 1):
        v = {"kd": np.zeros(n_nodes), "ks": np.ones(n_nodes)}
        for p in lobe:
            if p.name in fixed:
                val = fixed[p.name]
                v[p.name] = val[c] if val.ndim == 1 else val
            else:
                v[p.name] = nodes[p.name]
        basis.append(factory(v).eval(wi, wo).reshape(n, n_nodes))
    b_s = np.broadcast_to(np.stack(basis, axis=-1), (n, n_nodes, cc))  # (N, G, C')
    b_d = 1.0 / np.pi
    a11 = b_d * b_d * W.sum(axis=0)  # (C',)
    a12 = b_d * np.einsum("kc,kgc->gc", W, b_s)
    a22 = np.einsum("kc,kgc->gc", W, b_s * b_s)
    y1 = b_d * np.einsum("kc,kc->c", W, f2)
    y2 = np.einsum("kc,kgc,kc->gc", W, b_s, f2)
    yy = np.einsum("kc,kc->c", W, f2 * f2)

    def cost(kd: np.ndarray, ks: np.ndarray) -> np.ndarray:
        # each square as k·(k·a): a lobe node almost zero at every sample (a22 ~ 1e-300) gives
        # ks ~ f/b huge, whose ks² would overflow although ks²·a22 is of the order of the data
        return yy - 2 * (kd * y1 + ks * y2) + kd * (kd * a11) + 2 * kd * (ks * a12) + ks * (ks * a22)

    def ratio(num: np.ndarray, den: np.ndarray) -> np.ndarray:
        return np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0)

    shape = a22.shape
    kd_fix = fixed_linear.get("kd")
    ks_fix = fixed_linear.get("ks")
    if kd_fix is not None and ks_fix is not None:
        kd, ks = np.broadcast_to(kd_fix, shape), np.broadcast_to(ks_fix, shape)
    elif kd_fix is not None:
        kd = np.broadcast_to(kd_fix, shape)
        ks = np.maximum(ratio(y2 - kd * a12, a22), 0.0)
    elif ks_fix is not None:
        ks = np.broadcast_to(ks_fix, shape)
        kd = np.maximum(ratio(y1 - ks * a12, a11), 0.0)
    else:
        det = a11 * a22 - a12 * a12
        # 0 <= det <= a11·a22 (Cauchy–Schwarz); a det within rounding of 0 means the lobe is
        # the constant (or nothing) at the samples, and its solution is rounding noise
        solvable = det > 64 * np.finfo(float).eps * a11 * a22
        kd_in = ratio(a22 * y1 - a12 * y2, np.where(solvable, det, 0.0))
        ks_in = ratio(a11 * y2 - a12 * y1, np.where(solvable, det, 0.0))
        interior = solvable & (kd_in >= 0) & (ks_in >= 0)
        candidates = [
            (np.where(interior, kd_in, 0.0), np.where(interior, ks_in, 0.0), interior),
            (np.zeros(shape), np.maximum(ratio(y2, a22), 0.0), np.ones(shape, bool)),
            (np.broadcast_to(np.maximum(ratio(y1, a11), 0.0), shape), np.zeros(shape), np.ones(shape, bool)),
        ]
        costs = np.stack([np.where(ok, cost(a, b), np.inf) for a, b, ok in candidates])
        best = np.argmin(costs, axis=0)
        kd = np.choose(best, [a for a, _, _ in candidates])
        ks = np.choose(best, [b for _, b, _ in candidates])
    return kd, ks, cost(kd, ks)
