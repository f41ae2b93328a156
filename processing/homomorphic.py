"""Homomorphic factorization of BRDFs (McCool, Ang & Ahmad 2001): f ≈ p(ωi) · q(ωh) · p(ωo).

The reciprocal three-factor form of McCool et al.: one positive function p of the light and
of the view direction (the same p for both, so the product is reciprocal by construction)
and one positive function q of the half vector ωh, each tabulated on a
:class:`~processing.geometry.HemisphereGrid` of R×R cells and interpolated bilinearly between
cell centres (φ periodic, θ clamped to the first and last centres — texture look-ups). p's
grid is uniform in θ up to the data's zenith limit; q's is uniform in √θ over [0, 90°] (as
MERL spaces θh) so that a narrow specular peak around ωh = n gets fine cells.

The fit is theirs: take logs, log(f + ε) ≈ P(ωi) + Q(ωh) + P(ωo) with P = log p, Q = log q —
linear in the tabulated P and Q: every sample gives one equation touching the four
interpolation weights of P at ωi, of Q at ωh and of P at ωo. Least squares over the samples
(or the measured cells of a matrix), plus a small smoothness term (squared differences of
neighbouring cells: a graph Laplacian in the normal equations) so that cells no sample
touches are determined (harmonic in-filling), solved as normal equations (SuperLU,
``scipy.sparse.linalg.spsolve``, or a dense Cholesky where they fill in: every sample couples
P cells with Q cells). Then p = exp(P) and q = exp(Q), positive by construction.

The log fit weighs every *relative* error alike: a specular peak fits no better than the
diffuse floor, and the linear-domain error (dominated by the peak) can stay high.
``refine=k`` adds up to k Gauss–Newton sweeps on the linear-domain least squares (same
smoothness term, backtracking), starting from the log fit; p and q stay exponentials, so
positive. Cook–Torrance (kd 0.25, ks 0.6, m 0.25, n 1.5, Smith) at R = 16, 80°: relative
error 0.694 (log fit) and 0.267 (refined), against 0.767 for the rank-1 SVD of the standard
matrix and 0.226 for that of the half-diff matrix.

Conventions pinned down here (and tested):

- **ε**: the default is :func:`processing.factorize.log_epsilon` (10⁻³ × the median positive
  value; 1 for all-zero data), so that exact zeros (kd = 0 off the lobe) have a finite log.
  The reconstruction is f̂ = max(p(ωi) q(ωh) p(ωo) − ε, 0): the offset comes off again, and
  f̂ >= 0. All-zero data therefore gives p = q = 1, ε = 1 and f̂ = 0 exactly (error 0) — a
  clear result rather than an error.
- **Interpolation**: the fit interpolates P and Q (log-linear: exp of a bilinear blend of
  logs), which is what a shader decoding log-encoded textures computes; ``eval(...,
  interpolation="linear")`` blends p and q themselves, as a texture unit filtering float
  textures does (the two differ to second order in the ratio of neighbouring cells, and
  agree exactly at cell centres).
- **Scale ambiguity**: p·c and q/c² give the same product. The gauge is fixed so that log p
  and log q have the same mid-range (both factors then sit in the middle of float16's
  range, whatever the units of f).
- **Errors**: ``relative_error`` is ‖f − f̂‖_F / ‖f‖_F over the cells (samples) fitted, in
  the linear domain, as :mod:`processing.factorize` reports it (0 when both are 0);
  ``log_residual`` is the RMS of log(f̂ + ε) − log(f + ε) there (the fitted domain).
- exp() arguments are capped (:data:`_LOG_MAX` per factor) so that nothing overflows;
  non-finite input values raise a one-line ``ValueError``.
"""

from __future__ import annotations

import logging
import time
import warnings
from dataclasses import dataclass, field, replace
from typing import Any, Sequence

import numpy as np
import numpy.typing as npt
import scipy.linalg
import scipy.sparse
import scipy.sparse.linalg

from .factorize import log_epsilon
from .geometry import (
    ZENITH_SLACK,
    HemisphereGrid,
    as_directions,
    half_vector,
    vector_to_spherical,
    zenith_limit_deg,
    zenith_limit_rad,
)
from .parametrization import Parametrization, get_parametrization

__all__ = ["HomomorphicFactorization", "homomorphic_factorize", "DEFAULT_SMOOTHNESS", "STORAGES"]

log = logging.getLogger(__name__)

#: Default weight of the smoothness term: the mean squared difference of neighbouring cells
#: (over all neighbour pairs of both grids) counts this much against the mean squared log
#: residual of the samples. Small enough to bias a smooth separable BRDF by well under 1 %
#: (tests), large enough to fill untouched cells and keep the normal equations well posed.
DEFAULT_SMOOTHNESS = 1e-4

#: Cap on |log p| and |log q| (after the gauge is fixed): exp(3·230) ≈ 1e300 keeps the
#: product p·q·p finite.
_LOG_MAX = 230.0

#: The normal equations are solved densely (Cholesky) when at least this fraction of their
#: entries is non-zero and they have at most :data:`_DENSE_MAX` unknowns (R_p² + R_q²; 8192:
#: 0.5 GB of float64), else by SuperLU (``scipy.sparse.linalg.spsolve``).
_DENSE_FILL = 0.05
_DENSE_MAX = 8192

#: From this many q cells on (R_q = 32), the normal equations are solved by eliminating the
#: sparse Q block first (:func:`_solve_normal`): R_q = 64 takes 0.3 s instead of 3 s.
_SCHUR_MIN = 1024

#: Storage formats of :meth:`HomomorphicFactorization.quantized`.
STORAGES = ("float16", "uint8")


def _grid_lookup(grid: HemisphereGrid, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cells (..., 4) and bilinear weights (..., 4) between cell centres of the directions w
    (..., 3) (:meth:`HemisphereGrid.lookup`); ``inside`` (...): θ within the grid's zenith limit."""
    cells, weights = grid.lookup(w, "bilinear")
    inside = vector_to_spherical(w)[0] <= grid.max_zenith * (1 + 1e-12)
    return cells, weights, inside


def _neighbour_pairs(R: int) -> np.ndarray:
    """(E, 2) sequential indices of neighbouring cells of an R×R grid: along θ, along φ
    (periodic), and across the pole (the first θ ring's cell r1 with r1 + R/2, even R)."""
    r1, r2 = np.meshgrid(np.arange(R), np.arange(R), indexing="ij")
    k = R * r1 + r2
    pairs = [np.stack([k[:, :-1].ravel(), k[:, 1:].ravel()], axis=1)]
    if R > 1:
        pairs.append(np.stack([k.ravel(), np.roll(k, -1, axis=0).ravel()], axis=1))
    if R > 2 and R % 2 == 0:
        pairs.append(np.stack([k[: R // 2, 0], k[R // 2:, 0]], axis=1))
    out = np.concatenate(pairs, axis=0) if pairs else np.zeros((0, 2), np.int64)
    out = out[out[:, 0] != out[:, 1]]
    return np.unique(np.sort(out, axis=1), axis=0)


def _difference_operator(R: int) -> scipy.sparse.csr_matrix:
    e = _neighbour_pairs(R)
    rows = np.repeat(np.arange(e.shape[0]), 2)
    vals = np.tile([1.0, -1.0], e.shape[0])
    return scipy.sparse.csr_matrix((vals, (rows, e.ravel())), shape=(e.shape[0], R * R))


@dataclass(frozen=True, eq=False)
class HomomorphicFactorization:
    """f_r(ωi, ωo) ≈ p(ωi) · q(ωh) · p(ωo) − ε (module notes).

    Attributes
    ----------
    p, q : ndarray (R_p, R_p) and (R_q, R_q), float64, > 0
        The tabulated factors, image layout of :mod:`processing.textures`: row = φ index
        r1, column = θ index r2 (``p.reshape(-1)[k]`` is cell k = R·r1 + r2 of
        :attr:`p_grid`). p [√(1/sr)·…] and q carry the units of f only as a product.
    p_grid, q_grid : HemisphereGrid
        p over ωi and ωo (uniform in θ up to the zenith limit); q over ωh (√θ spacing, 90°).
    epsilon : float
        ε of the logs [1/sr].
    relative_error : float
        ‖f − f̂‖_F / ‖f‖_F over the fitted cells or samples, linear domain (module notes).
    log_residual : float
        RMS of log(f̂ + ε) − log(f + ε) over the same points (unweighted).
    seconds : float
        Wall time of the fit [s] (of the re-scoring, for :meth:`quantized`).
    smoothness : float
        Weight of the smoothness term the fit used.
    samples : int
        Number of cells or samples fitted.
    iterations : int
        Gauss–Newton sweeps of the linear-domain refinement (0: McCool et al.'s log fit).
    storage : str
        "float64" for a fit; "float16" or "uint8" (log-encoded) after :meth:`quantized`.
    codes : dict or None
        After :meth:`quantized`: the stored arrays ("p", "q"; float16, or uint8 codes) and for
        "uint8" the decoding log p = "p_offset" + "p_step"·code (same for q).
    """

    p: np.ndarray
    q: np.ndarray
    p_grid: HemisphereGrid
    q_grid: HemisphereGrid
    epsilon: float
    relative_error: float
    log_residual: float
    seconds: float
    smoothness: float
    samples: int
    iterations: int = 0
    storage: str = "float64"
    codes: dict | None = None
    # the fitted points, for reconstruct() and quantized(): directions, values, which of the
    # output cells were fitted, and the output's shape (a matrix, or the samples)
    _wi: np.ndarray | None = field(default=None, repr=False)
    _wo: np.ndarray | None = field(default=None, repr=False)
    _values: np.ndarray | None = field(default=None, repr=False)
    _stored: np.ndarray | None = field(default=None, repr=False)
    _shape: tuple = field(default=(), repr=False)
    _used: np.ndarray | None = field(default=None, repr=False)

    def eval(self, wi: npt.ArrayLike, wo: npt.ArrayLike, interpolation: str = "log") -> np.ndarray:
        """f̂ [1/sr] for unit directions (..., 3), broadcast against each other.

        0 wherever ωi or ωo is at or below the horizon (as :mod:`processing.models`); NaN for
        NaN directions and for directions above the horizon but beyond p's zenith limit
        (never fitted, as :class:`processing.textures.TextureBRDF`). Reciprocal exactly:
        eval(wi, wo) == eval(wo, wi) bit for bit. ``interpolation``: "log" (the fitted
        model) or "linear" (blend p and q themselves; module notes).
        """
        if interpolation not in ("log", "linear"):
            raise ValueError("HomomorphicFactorization.eval: interpolation must be 'log' or 'linear', "
                             f"got {interpolation!r}")
        wi = as_directions(wi, "HomomorphicFactorization.eval wi", dtype=np.float64)
        wo = as_directions(wo, "HomomorphicFactorization.eval wo", dtype=np.float64)
        wi, wo = np.broadcast_arrays(wi, wo)
        nan = np.isnan(wi).any(axis=-1) | np.isnan(wo).any(axis=-1)
        pole = np.array([0.0, 0.0, 1.0])
        wi = np.where(nan[..., None], pole, wi)
        wo = np.where(nan[..., None], pole, wo)
        above = (wi[..., 2] > 0) & (wo[..., 2] > 0)
        ci, ai, in_i = _grid_lookup(self.p_grid, wi)
        co, ao, in_o = _grid_lookup(self.p_grid, wo)
        ch, ah, _ = _grid_lookup(self.q_grid, half_vector(wi, wo))
        p, q = self.p.reshape(-1), self.q.reshape(-1)
        if interpolation == "log":
            P, Q = np.log(p), np.log(q)
            s = (np.einsum("...c,...c->...", ai, P[ci]) + np.einsum("...c,...c->...", ao, P[co])) \
                + np.einsum("...c,...c->...", ah, Q[ch])  # P_i + P_o first: symmetric in ωi, ωo
            prod = np.exp(np.minimum(s, 3 * _LOG_MAX))
        else:
            prod = (np.einsum("...c,...c->...", ai, p[ci]) * np.einsum("...c,...c->...", ao, p[co])) \
                * np.einsum("...c,...c->...", ah, q[ch])
        f = np.maximum(prod - self.epsilon, 0.0)
        f = np.where(above, np.where(in_i & in_o, f, np.nan), 0.0)
        return np.where(nan, np.nan, f)

    def reconstruct(self, interpolation: str = "log") -> np.ndarray:
        """f̂ at the fitted points, in the input's layout: a matrix (N, N') for a matrix or a
        model — every cell pair's centre, fitted or not (a completion), 0 at structurally
        empty ones — or (S,) for samples."""
        if self._wi is None or self._wo is None or self._stored is None:
            raise ValueError("HomomorphicFactorization.reconstruct: no fitted points (built directly, not by "
                             "homomorphic_factorize); use eval(wi, wo)")
        out = np.zeros(int(np.prod(self._shape)))
        out[self._stored] = self.eval(self._wi, self._wo, interpolation)
        return out.reshape(self._shape)

    def _score(self, interpolation: str = "log") -> tuple[float, float]:
        """(relative error, log residual) at the fitted points (NaN without any)."""
        if self._wi is None:
            return float("nan"), float("nan")
        assert self._wo is not None and self._values is not None  # homomorphic_factorize sets all fitted points
        fh = self.eval(self._wi[self._used], self._wo[self._used], interpolation)
        return _errors(self._values, fh, self.epsilon)

    def quantized(self, storage: str = "float16", interpolation: str = "log") -> "HomomorphicFactorization":
        """The factorization with p and q rounded to a storage format, re-scored.

        ``storage``: "float16" (p and q themselves, clipped to float16's positive range) or
        "uint8" (log-encoded: log p = offset + step·code, code 0…255 spanning log p's range;
        the same for q). Returns a HomomorphicFactorization whose p, q are the decoded
        values (float64), ``codes`` the stored arrays, ``relative_error`` / ``log_residual``
        those of the rounded factors at the fitted points (``interpolation`` as in
        :meth:`eval`; NaN for a factorization built directly, without fitted points).

        Pointwise, float16 changes p·q·p by at most (1 + 2⁻¹¹)³ − 1 ≈ 1.5·10⁻³ relative
        (uint8: exp(step_p + step_q/2) − 1), so the error moves by at most that times
        ‖f̂ + ε‖ / ‖f‖.
        """
        if isinstance(storage, type) or isinstance(storage, np.dtype):
            storage = np.dtype(storage).name
        if storage not in STORAGES:
            raise ValueError(f"HomomorphicFactorization.quantized: storage must be one of {', '.join(STORAGES)}, "
                             f"got {storage!r}")
        t0 = time.perf_counter()
        codes: dict = {}
        new = {}
        for name in ("p", "q"):
            a = getattr(self, name)
            if storage == "float16":
                fi = np.finfo(np.float16)
                c = np.clip(a, float(fi.smallest_subnormal), float(fi.max)).astype(np.float16)
                codes[name] = c
                new[name] = c.astype(np.float64)
            else:
                la = np.log(a)
                lo, hi = float(la.min()), float(la.max())
                step = (hi - lo) / 255.0
                c = np.zeros(a.shape, np.uint8) if step == 0 else np.rint((la - lo) / step).astype(np.uint8)
                codes[name], codes[f"{name}_offset"], codes[f"{name}_step"] = c, lo, step
                new[name] = np.exp(lo + step * c.astype(np.float64))
        out = replace(self, p=new["p"], q=new["q"], storage=storage, codes=codes)
        err, lres = out._score(interpolation)
        return replace(out, relative_error=err, log_residual=lres, seconds=time.perf_counter() - t0)


def _errors(f: np.ndarray, fh: np.ndarray, eps: float) -> tuple[float, float]:
    big = max(float(np.max(np.abs(f), initial=0.0)), float(np.max(np.abs(fh), initial=0.0)))
    s = big if big > 0 else 1.0  # scaled: squares of 1e200 would overflow
    d = (f - fh) / s
    norm, sq = float(np.linalg.norm(f / s)), float(np.dot(d, d))
    rel = (0.0 if sq == 0.0 else float("inf")) if norm == 0.0 else float(np.sqrt(sq) / norm)
    r = np.log(fh + eps) - np.log(f + eps)
    return rel, float(np.sqrt(np.mean(r * r))) if r.size else 0.0


def homomorphic_factorize(data: Any, resolution: int | None = None, *,
                          factor_resolution: int | Sequence[int] | None = None,
                          epsilon: float | None = None, smoothness: float = DEFAULT_SMOOTHNESS,
                          max_zenith_deg: float | None = None, parametrization: str | Parametrization = "standard",
                          weights: str | npt.ArrayLike | None = None,
                          refine: int = 0) -> Any:  # a HomomorphicFactorization, a tuple of them for a stack (Returns)
    """Fit f_r ≈ p(ωi) · q(ωh) · p(ωo) (McCool et al. 2001) in the log domain; see the module notes.

    Parameters
    ----------
    data : BRDFMatrix, array_like (N, N') or (C, N, N'), BRDF model, or (wi, wo, values)
        - a :class:`processing.matrix.BRDFMatrix`: its MEASURED and SYMMETRY cells are fitted
          at their cell-pair centres in its parametrization (MISSING and EMPTY never);
        - a matrix as :func:`processing.matrix.brdf_matrix` returns it (R² × R², all valid
          cells fitted; a channel stack gives one factorization per channel), in
          ``parametrization`` with ``max_zenith_deg``;
        - a model with ``eval(wi, wo)``: sampled with ``brdf_matrix(model, resolution, ...)``;
        - a tuple ``(wi, wo, values)`` of scattered samples: unit directions (S, 3) each and
          f_r (S,).
    resolution : int, optional
        R of the matrix a model is sampled on (required for a model; for a matrix it must
        agree with the matrix if given).
    factor_resolution : int or (int, int), optional
        R_p and R_q of the factor grids (one int: both). Default: the matrix's R (16 for
        samples).
    epsilon : float, optional
        ε [1/sr] > 0; default :func:`processing.factorize.log_epsilon` of the fitted values.
    smoothness : float
        Weight λ >= 0 of the smoothness term (:data:`DEFAULT_SMOOTHNESS`): the objective is
        mean_s w_s r_s² / mean_s w_s + λ · (mean squared neighbour difference of P and of Q).
        λ = 0 needs every cell touched by some sample.
    max_zenith_deg : float, optional
        Zenith limit [deg] of the data and of p's grid, in (0, 90]. Default: the matrix's
        (BRDFMatrix), else 90.
    parametrization : str or Parametrization
        Of a plain matrix or a sampled model: "standard" or "half-diff".
    weights : None, "solid_angle" or array_like
        Per-equation weights of the log-domain fit: uniform (None, McCool et al.'s),
        "solid_angle" (matrix inputs: the product of the row and column cells' solid
        angles), or one weight >= 0 per sample / per matrix cell.

    refine : int
        Gauss–Newton sweeps (at most; stops when the objective stalls) that refine the log
        fit towards the linear-domain least squares Σ w (p q p − (f + ε))² / Σ w (f + ε)²
        (plus the same smoothness term), with backtracking. 0 (default): the log fit alone,
        as McCool et al. — it weighs every relative error alike, so a specular peak fits no
        better than the diffuse floor; a few sweeps trade log-domain for linear-domain
        (``relative_error``) accuracy. p and q stay positive either way.

    Returns
    -------
    HomomorphicFactorization, or a tuple of them (one per channel) for a channel stack.

    Raises
    ------
    ValueError
        On non-finite or negative-beyond-ε values in the fitted cells, mismatched shapes, no
        cell to fit, bad resolutions, ε, smoothness or weights — one line naming the input.
    """
    t0 = time.perf_counter()
    name = "homomorphic_factorize"
    if not (isinstance(smoothness, (int, float, np.floating, np.integer)) and np.isfinite(smoothness)
            and smoothness >= 0):
        raise ValueError(f"{name}: smoothness must be a finite number >= 0, got {smoothness!r}")
    if isinstance(refine, bool) or not isinstance(refine, (int, np.integer)) or refine < 0:
        raise ValueError(f"{name}: refine must be an integer >= 0 (Gauss–Newton sweeps), got {refine!r}")
    if epsilon is not None and not (np.isfinite(epsilon) and epsilon > 0):
        raise ValueError(f"{name}: epsilon must be finite and > 0 [1/sr], got {epsilon!r}")

    if isinstance(data, tuple) and len(data) == 3:
        wi, wo, values = data
        z = 90.0 if max_zenith_deg is None else zenith_limit_deg(max_zenith_deg, name)
        wi = as_directions(wi, f"{name} wi", dtype=np.float64)
        wo = as_directions(wo, f"{name} wo", dtype=np.float64)
        values = np.asarray(values, dtype=np.float64)
        if values.ndim != 1 or wi.shape != (values.size, 3) or wo.shape != (values.size, 3):
            raise ValueError(f"{name}: samples need wi, wo of shape (S, 3) and values (S,), got {wi.shape}, "
                             f"{wo.shape}, {values.shape}")
        if np.isnan(wi).any() or np.isnan(wo).any():
            raise ValueError(f"{name}: wi or wo holds NaN directions; expected unit vectors")
        zlim = zenith_limit_rad(z)
        for label, w in (("wi", wi), ("wo", wo)):
            bad = (w[:, 2] <= 0) | (vector_to_spherical(w)[0] > zlim + ZENITH_SLACK)
            if bad.any():
                raise ValueError(f"{name}: {int(bad.sum())} sample(s) have {label} at or below the horizon or beyond "
                                 f"max_zenith_deg={z:g} (first: sample {int(np.argmax(bad))}); "
                                 "expected directions on the grid")
        wts = _weights(weights, None, values.shape, name)
        rp, rq = _factor_resolution(factor_resolution, 16, name)
        return _fit(wi, wo, values, wts, np.ones(values.size, bool), values.shape, rp, rq, z, epsilon, smoothness,
                    refine, t0)

    if hasattr(data, "values") and hasattr(data, "state"):  # a BRDFMatrix
        if resolution is not None and int(resolution) != data.resolution:
            raise ValueError(f"{name}: resolution={resolution!r} disagrees with the BRDFMatrix's R={data.resolution}")
        z = float(data.max_zenith_deg) if max_zenith_deg is None else zenith_limit_deg(max_zenith_deg, name)
        if z != float(data.max_zenith_deg):
            raise ValueError(f"{name}: max_zenith_deg={max_zenith_deg!r} disagrees with the BRDFMatrix's "
                             f"{data.max_zenith_deg:g}")
        return _fit_matrix(np.asarray(data.values, np.float64), np.asarray(data.mask), data.resolution, z,
                           data.parametrization, weights, factor_resolution, epsilon, smoothness, refine, t0, name)

    if hasattr(data, "eval") or callable(data):
        from .matrix import brdf_matrix

        if resolution is None:
            raise ValueError(f"{name}: a model needs resolution (the R of the matrix it is sampled on)")
        z = 90.0 if max_zenith_deg is None else zenith_limit_deg(max_zenith_deg, name)
        data = brdf_matrix(data, resolution, parametrization=parametrization, max_zenith_deg=z)
    else:
        z = 90.0 if max_zenith_deg is None else zenith_limit_deg(max_zenith_deg, name)
    m = np.asarray(data, dtype=np.float64)
    if m.ndim not in (2, 3) or m.shape[-1] != m.shape[-2]:
        raise ValueError(f"{name}: a matrix must be (N, N) or (C, N, N) with N = R², got shape {m.shape}")
    R = int(round(np.sqrt(m.shape[-1])))
    if R * R != m.shape[-1] or (resolution is not None and int(resolution) != R):
        raise ValueError(f"{name}: a {m.shape[-1]}×{m.shape[-1]} matrix is not R² × R² for R = "
                         f"{resolution if resolution is not None else 'an integer'}")
    p = get_parametrization(parametrization)
    valid = p.valid(R, z)
    if m.ndim == 3:
        return tuple(_fit_matrix(m[c], valid, R, z, p.name, weights, factor_resolution, epsilon, smoothness, refine,
                                 time.perf_counter(), name) for c in range(m.shape[0]))
    return _fit_matrix(m, valid, R, z, p.name, weights, factor_resolution, epsilon, smoothness, refine, t0, name)


def _factor_resolution(fr: int | Sequence[int] | None, default: int, name: str) -> tuple[int, int]:
    given: Any = default if fr is None else fr  # an integer or a pair, checked here
    pair = (given, given) if np.ndim(given) == 0 else tuple(given)
    if len(pair) != 2 or any(isinstance(r, bool) or not isinstance(r, (int, np.integer)) or r < 1 for r in pair):
        raise ValueError(f"{name}: factor_resolution must be an integer >= 1 or a pair (R_p, R_q) of them, "
                         f"got {given!r}")
    return int(pair[0]), int(pair[1])


def _weights(weights: str | npt.ArrayLike | None, solid_angle: np.ndarray | None, shape: tuple[int, ...],
             name: str) -> np.ndarray | None:
    if weights is None:
        return None
    if isinstance(weights, str):
        if weights != "solid_angle" or solid_angle is None:
            choices = "None, an array or 'solid_angle'" if solid_angle is not None else "None or an array (samples)"
            raise ValueError(f"{name}: weights must be {choices}, got {weights!r}")
        return solid_angle
    w = np.asarray(weights, dtype=np.float64)
    if w.shape != tuple(shape):
        raise ValueError(f"{name}: weights has shape {w.shape}; expected {tuple(shape)}, one per sample / cell")
    if not np.isfinite(w).all() or (w < 0).any():
        raise ValueError(f"{name}: weights must be finite and >= 0")
    return w


def _fit_matrix(m: np.ndarray, use: np.ndarray, R: int, z: float, parametrization: str | Parametrization,
                weights: str | npt.ArrayLike | None, factor_resolution: int | Sequence[int] | None,
                epsilon: float | None, smoothness: float, refine: int, t0: float,
                name: str) -> HomomorphicFactorization:
    p = get_parametrization(parametrization)
    wi, wo, valid = p.centres(R, z)
    use = use & valid
    sa_r, sa_c = p.solid_angles(R, z)
    w = _weights(weights, sa_r[:, None] * sa_c[None, :], m.shape, name)
    # every valid cell pair is stored (reconstruct() is a completion); the fitted ones are marked
    rp, rq = _factor_resolution(factor_resolution, R, name)
    out_idx = np.flatnonzero(valid.ravel())
    fitted = use.ravel()[out_idx]
    return _fit(wi.reshape(-1, 3)[out_idx], wo.reshape(-1, 3)[out_idx], m.ravel()[out_idx],
                None if w is None else w.ravel()[out_idx], fitted, m.shape, rp, rq, z, epsilon, smoothness, refine, t0,
                out_idx=out_idx)


def _fit(wi: np.ndarray, wo: np.ndarray, values: np.ndarray, w: np.ndarray | None, used: np.ndarray,
         shape: tuple[int, ...], rp: int, rq: int, z: float, epsilon: float | None, smoothness: float, refine: int,
         t0: float, out_idx: np.ndarray | None = None) -> HomomorphicFactorization:
    """The fit proper. wi, wo, values (n, 3), (n, 3), (n,): the stored points; ``used`` (n,)
    the fitted ones; ``out_idx`` where the stored points go in the flat output (default all)."""
    name = "homomorphic_factorize"
    if not used.any():
        raise ValueError(f"{name}: no cell or sample to fit (every cell MISSING or structurally empty)")
    f = values[used]
    bad = ~np.isfinite(f)
    if bad.any():
        raise ValueError(f"{name}: {int(bad.sum())} non-finite value(s) among the fitted cells/samples "
                         f"(first at fitted point {int(np.argmax(bad))}); expected finite f_r")
    eps = log_epsilon(f) if epsilon is None else float(epsilon)
    low = f + eps <= 0
    if low.any():
        raise ValueError(f"{name}: log(f + ε) needs f > −ε (ε = {eps:.3g}); {int(low.sum())} value(s) are <= −ε, "
                         f"minimum {f.min():.3g}; pass a larger epsilon")
    # Fit t = (f + ε)/scale, scale = max(f + ε), and put log(scale) into Q afterwards: the log
    # fit is equivariant under it, and the Gauss–Newton weights (t²) cannot overflow.
    log_scale = float(np.log(np.max(f + eps)))
    t = np.exp(np.log(f + eps) - log_scale)
    y = np.log(f + eps) - log_scale
    wts = np.ones(f.size) if w is None else w[used]
    if not (wts.sum() > 0):
        raise ValueError(f"{name}: the weights of the fitted points sum to 0; nothing to fit")

    p_grid, q_grid = HemisphereGrid(rp, zenith_limit_rad(z)), HemisphereGrid(rq, np.pi / 2, "sqrt")
    npc, nq = p_grid.size, q_grid.size
    fi, fo = wi[used], wo[used]
    ci, ai, _ = _grid_lookup(p_grid, fi)
    co, ao, _ = _grid_lookup(p_grid, fo)
    ch, ah, _ = _grid_lookup(q_grid, half_vector(fi, fo))
    S = f.size
    rows = np.repeat(np.arange(S), 12)
    cols = np.concatenate([ci, co, ch + npc], axis=1).ravel()
    vals = np.concatenate([ai, ao, ah], axis=1).ravel()
    A = scipy.sparse.csr_matrix((vals, (rows, cols)), shape=(S, npc + nq))  # duplicates are summed
    n = npc + nq
    reg = scipy.sparse.csc_matrix((n, n))
    if smoothness > 0:
        blocks = []
        for d in (_difference_operator(rp), _difference_operator(rq)):
            blocks.append(d.T @ d / d.shape[0] if d.shape[0] else scipy.sparse.csr_matrix((d.shape[1],) * 2))
        reg = smoothness * scipy.sparse.block_diag(blocks, format="csc")

    def solve(wn: np.ndarray, rhs_data: np.ndarray, x0: np.ndarray | None = None) -> np.ndarray:
        """argmin of Σ wn (A x − ·)² + reg: (AᵀWA + reg + pin) x = rhs. Gauge: P + c, Q − 2c
        fit the same; pin P at cell 0 (the null direction moves every P cell) and re-centre
        afterwards — the pin costs nothing at the optimum (for a step δ: pins δ at 0)."""
        atw = (A.T @ scipy.sparse.diags(wn)).tocsr()
        normal = (atw @ A + reg).tocsc()
        scale = float(normal.diagonal().mean()) or 1.0
        normal = (normal + scipy.sparse.csc_matrix(([scale], ([0], [0])), shape=normal.shape)).tocsc()
        rhs = atw @ rhs_data - (reg @ x0 if x0 is not None else 0.0)
        sol = _solve_normal(normal, rhs, npc)
        if not np.isfinite(sol).all():
            raise ValueError(f"{name}: the normal equations are singular (cells no sample touches and smoothness=0?); "
                             f"raise smoothness or lower factor_resolution")
        return sol

    x = solve(wts / wts.sum(), y)
    sweeps = 0
    if refine:  # Gauss–Newton on Σ w (exp(A x) − (f + ε))² / Σ w (f + ε)² + reg (module notes)
        z_norm = float(np.dot(wts, t * t))  # t <= 1: no overflow; > 0 since the weights sum to > 0

        def objective(xx: np.ndarray) -> tuple[float, np.ndarray]:
            with np.errstate(over="ignore", invalid="ignore"):  # an overshooting step: inf, rejected
                g = np.exp(np.minimum(A @ xx, 3 * _LOG_MAX))
                obj = float(np.dot(wts, (g - t) ** 2)) / z_norm + float(xx @ (reg @ xx))
            return (obj if np.isfinite(obj) else np.inf), g

        obj, g = objective(x)
        for _ in range(int(refine)):
            step = solve(wts * g * g / z_norm, (t - g) / g, x)
            for _halving in range(30):  # backtracking: a Gauss–Newton step can overshoot
                new_obj, new_g = objective(x + step)
                if new_obj <= obj:
                    break
                step = 0.5 * step
            else:
                break
            converged = obj - new_obj <= 1e-10 * obj
            x, obj, g, sweeps = x + step, new_obj, new_g, sweeps + 1
            if converged:
                break
    P, Q = x[:npc], x[npc:] + log_scale
    c = (0.5 * (Q.max() + Q.min()) - 0.5 * (P.max() + P.min())) / 3.0
    P, Q = np.clip(P + c, -_LOG_MAX, _LOG_MAX), np.clip(Q - 2 * c, -_LOG_MAX, _LOG_MAX)

    fitted_flat = np.zeros(int(np.prod(shape)), bool)
    idx = np.arange(wi.shape[0]) if out_idx is None else out_idx
    fitted_flat[idx] = True  # every stored point is reconstructed
    result = HomomorphicFactorization(
        np.exp(P).reshape(rp, rp), np.exp(Q).reshape(rq, rq), p_grid, q_grid, eps, 0.0, 0.0, 0.0, float(smoothness),
        int(S), sweeps, _wi=wi, _wo=wo, _values=f, _stored=fitted_flat, _shape=tuple(shape), _used=used)
    err, lres = result._score()
    seconds = time.perf_counter() - t0
    log.info("homomorphic_factorize: %d points, p %dx%d, q %dx%d, smoothness %g: relative error %.3g "
             "(log RMS %.3g) in %.3g s", S, rp, rp, rq, rq, smoothness, err, lres, seconds)
    return replace(result, relative_error=err, log_residual=lres, seconds=seconds)


def _solve_normal(normal: scipy.sparse.csc_matrix, rhs: np.ndarray, npc: int) -> np.ndarray:
    """Solve the (symmetric positive definite, unless singular) normal equations; NaN if singular.

    Every sample couples P cells with Q cells, so the matrix fills in. With many Q cells
    (:data:`_SCHUR_MIN`) the Q block — sparse, since a sample touches 4 neighbouring q cells —
    is eliminated (Schur complement on the P block, SuperLU for the Q block); otherwise a
    dense Cholesky where the matrix is dense enough (:data:`_DENSE_FILL`), else SuperLU.
    """
    n = normal.shape[0]
    nq = n - npc
    try:
        if nq >= _SCHUR_MIN:
            pp, pq = normal[:npc, :npc].toarray(), normal[:npc, npc:].tocsr()
            lu = scipy.sparse.linalg.splu(normal[npc:, npc:].tocsc())
            x_qp = lu.solve(np.asfortranarray(pq.T.toarray()))  # C⁻¹ Bᵀ, (nq, npc)
            y_q = lu.solve(rhs[npc:])
            if pq.nnz > _DENSE_FILL * pq.shape[0] * pq.shape[1]:
                pq = pq.toarray()  # BLAS for the Schur product: the sparse kernel is 10× slower here
            schur = pp - pq @ x_qp
            x_p = scipy.linalg.cho_solve(scipy.linalg.cho_factor(schur, check_finite=False), rhs[:npc] - pq @ y_q,
                                         check_finite=False)
            return np.concatenate([x_p, y_q - x_qp @ x_p])
        if normal.nnz > _DENSE_FILL * n * n and n <= _DENSE_MAX:
            return scipy.linalg.cho_solve(scipy.linalg.cho_factor(normal.toarray(), check_finite=False), rhs,
                                          check_finite=False)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", scipy.sparse.linalg.MatrixRankWarning)
            return np.asarray(scipy.sparse.linalg.spsolve(normal, rhs), dtype=np.float64)
    except (np.linalg.LinAlgError, RuntimeError):  # Cholesky: not positive definite; SuperLU: singular factor
        return np.full(n, np.nan)
