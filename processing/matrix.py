"""The N×N BRDF matrix of the slides (12.4.2): rows are light cells ωi, columns view cells ωo.

The hemisphere is discretized by :class:`processing.geometry.HemisphereGrid` (R steps in θ
and in φ, N = R² cells) and every cell is numbered with the slides' sequential index
``k = R·r1 + r2`` — r1 the φ index, r2 the θ index — 0-based here (the slides count from 1).
``M[k, l] = f_r(ωi^k → ωo^l)`` [1/sr].

Two ways to get a matrix:

- :func:`brdf_matrix` evaluates an analytic model at the cell centres (point samples, not
  cell averages).
- :meth:`BRDFMatrix.from_samples` bins scattered gonio readings into the cells (mean per
  cell, count, variance) and fills the cells nobody measured from the declared symmetries
  (isotropy, Helmholtz reciprocity) before anything else sees the data. Every cell carries
  a :class:`CellState`.

Channel layout: a model with C channels (e.g. RGB parameters) gives an array **(C, N, N)**,
channel first, so that every ``M[c]`` is a C-contiguous N×N matrix that LAPACK can take
without a copy; :func:`processing.factorize.factorize` factorizes such a stack channel by
channel.
"""

from __future__ import annotations

import enum
import logging
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import numpy.typing as npt

from .geometry import HemisphereGrid, spherical_to_vector, zenith_grid
from .parametrization import Parametrization, get_parametrization
from .samples import binned_mean_and_m2, checked_samples, variance_of_mean

__all__ = ["CellState", "BRDFMatrix", "brdf_matrix", "grid_for"]

log = logging.getLogger(__name__)

#: Direction pairs evaluated per model call in :func:`brdf_matrix`. A Cook–Torrance
#: evaluation keeps ~20 temporaries of (pairs, 3) float64; 2**20 pairs bound them to a few
#: hundred MB while keeping the per-call overhead negligible (R = 64: 16 calls).
_PAIRS_PER_CHUNK = 2**20


class CellState(enum.IntEnum):
    """Where the value of a matrix cell comes from (stored as uint8 in :attr:`BRDFMatrix.state`)."""

    MISSING = 0  #: nobody measured it, and no declared symmetry supplies it (value NaN)
    MEASURED = 1  #: the mean of the samples binned into this very cell
    SYMMETRY = 2  #: copied from measured cells equivalent under isotropy / reciprocity
    EMPTY = 3  #: structurally empty: no direction pair of the domain maps there (value 0)


def grid_for(resolution: int, max_zenith_deg: float = 90.0) -> HemisphereGrid:
    """The :class:`HemisphereGrid` of R = ``resolution`` cells up to ``max_zenith_deg`` [deg]."""
    return zenith_grid(resolution, max_zenith_deg, who="BRDF matrix")


def brdf_matrix(model: Any, resolution: int, *, parametrization: str | Parametrization = "standard",
                max_zenith_deg: float = 90.0) -> np.ndarray:
    """Evaluate a BRDF model at all N² (ωi, ωo) cell-centre pairs (slides 12.4.2, step 3).

    Parameters
    ----------
    model : object with ``eval(wi, wo)``, or a callable ``f(wi, wo)``
        A :mod:`processing.models` BRDF (or anything with the same contract: unit vectors
        (..., 3) in, f_r [1/sr] of shape (...) or (..., C) out).
    resolution : int
        R, the number of steps in θ and in φ; N = R².
    parametrization : str or Parametrization
        What rows and columns stand for (:mod:`processing.parametrization`): "standard"
        (ωi, ωo; the default) or "half-diff" (ωh, ωd).
    max_zenith_deg : float
        Upper edge of the last θ cell [deg], in (0, 90] (half-diff: the limit on θi and θo).

    Returns
    -------
    ndarray, float64, shape (N, N) or (C, N, N)
        ``M[k, l] = f_r(ωi^k → ωo^l)`` with k, l the 0-based sequential cell indices
        ``R·r1 + r2`` (r1 φ index, r2 θ index) of the row and column grids. Models with C
        channels give the channel-first stack (C, N, N). Structurally empty cell pairs
        (``parametrization.valid`` False) hold 0.

    Raises
    ------
    ValueError
        If the model returns non-finite values (a matrix with NaN would poison every
        factorization downstream) or an unexpected shape.
    """
    p = get_parametrization(parametrization)
    grid = grid_for(resolution, max_zenith_deg)
    f = model.eval if hasattr(model, "eval") else model
    if not callable(f):
        raise TypeError(f"brdf_matrix: model must have eval(wi, wo) or be callable, got {type(model).__name__}")
    if p.name != "standard":
        return _pairs_matrix(f, model, p, resolution, max_zenith_deg)
    w = grid.directions()  # (N, 3)
    n = grid.size
    rows = max(1, _PAIRS_PER_CHUNK // n)
    out = None
    for start in range(0, n, rows):  # a loop over row blocks (≤ 16 at R = 64), not over cells
        block = np.asarray(f(w[start:start + rows, None, :], w[None, :, :]), dtype=np.float64)
        stop = min(start + rows, n)
        if block.shape[:2] != (stop - start, n) or block.ndim > 3:
            raise ValueError(f"brdf_matrix: model returned shape {block.shape} for {(stop - start, n)} pairs; "
                             "expected (pairs...) or (pairs..., C)")
        if out is None:
            out = np.empty((n, n) if block.ndim == 2 else (block.shape[2], n, n))
        bad = ~np.isfinite(block)
        if bad.any():
            i, j = np.argwhere(bad)[0][:2]
            raise ValueError(f"brdf_matrix: model {model!r} gave {int(bad.sum())} non-finite value(s) in rows "
                             f"{start}..{stop - 1}, e.g. at cell pair ({start + i}, {j}); expected finite f_r")
        if block.ndim == 2:
            out[start:stop] = block
        else:
            out[:, start:stop] = np.moveaxis(block, 2, 0)
    assert out is not None  # a HemisphereGrid has >= 1 cell, so the loop filled it
    log.debug("brdf_matrix: %r at R=%d (N=%d), max_zenith=%g deg", model, resolution, n, max_zenith_deg)
    return out


def _pairs_matrix(f: Callable[[np.ndarray, np.ndarray], npt.ArrayLike], model: Any, p: Parametrization,
                  resolution: int, max_zenith_deg: float) -> np.ndarray:
    """brdf_matrix in a parametrization whose cell pairs are not a product of two grids of
    directions: evaluated at the valid pairs' centres, in chunks; 0 at the empty ones."""
    wi, wo, valid = p.centres(resolution, max_zenith_deg)
    rows, cols = valid.shape
    idx = np.flatnonzero(valid)
    wi, wo = wi.reshape(-1, 3)[idx], wo.reshape(-1, 3)[idx]
    out = None
    for start in range(0, idx.size, _PAIRS_PER_CHUNK):
        stop = min(start + _PAIRS_PER_CHUNK, idx.size)
        block = np.asarray(f(wi[start:stop], wo[start:stop]), dtype=np.float64)
        if block.shape[:1] != (stop - start,) or block.ndim > 2:
            raise ValueError(f"brdf_matrix: model returned shape {block.shape} for {stop - start} pairs; "
                             "expected (pairs,) or (pairs, C)")
        if out is None:
            out = np.zeros((rows * cols,) if block.ndim == 1 else (block.shape[1], rows * cols))
        bad = ~np.isfinite(block)
        if bad.any():
            cell = idx[start + np.argwhere(bad)[0][0]]
            raise ValueError(f"brdf_matrix: model {model!r} gave {int(bad.sum())} non-finite value(s), e.g. at cell "
                             f"pair ({cell // cols}, {cell % cols}) of the {p.name} matrix; expected finite f_r")
        if block.ndim == 1:
            out[idx[start:stop]] = block
        else:
            out[:, idx[start:stop]] = block.T
    if out is None:  # no valid pair at all
        return np.zeros((rows, cols))
    return out.reshape(out.shape[:-1] + (rows, cols))


@dataclass(frozen=True, eq=False)
class BRDFMatrix:
    """A binned, symmetry-filled measured BRDF matrix.

    Attributes
    ----------
    resolution : int
        R; the matrix is N×N with N = R².
    max_zenith_deg : float
        Upper θ edge of the grid [deg].
    values : ndarray (N, N) float64
        Mean f_r [1/sr] per cell; NaN where :attr:`state` is MISSING.
    count : ndarray (N, N) int64
        Number of samples averaged into the value: the cell's own samples (MEASURED), the
        pooled samples of all measured cells of its symmetry class (SYMMETRY), 0 (MISSING).
    variance : ndarray (N, N) float64
        Estimated variance of the value (the mean) [(1/sr)²]: Σ vₛ / n² from given
        per-sample variances vₛ, else s²/n from the spread (s² with n − 1 in the
        denominator). NaN where it cannot be estimated (one sample and no given variance)
        and where MISSING.
    state : ndarray (N, N) uint8
        :class:`CellState` per cell.
    isotropic, reciprocal : bool
        The symmetries that were declared (and used for filling).
    parametrization : str
        What rows and columns stand for (:mod:`processing.parametrization`).
    """

    resolution: int
    max_zenith_deg: float
    values: np.ndarray
    count: np.ndarray
    variance: np.ndarray
    state: np.ndarray
    isotropic: bool = False
    reciprocal: bool = False
    parametrization: str = "standard"

    @property
    def grid(self) -> HemisphereGrid:
        """The row grid (in the standard parametrization, rows and columns share it)."""
        return self.grids[0]

    @property
    def grids(self) -> tuple[HemisphereGrid, HemisphereGrid]:
        """(row grid, column grid)."""
        return get_parametrization(self.parametrization).grids(self.resolution, self.max_zenith_deg)

    @property
    def mask(self) -> np.ndarray:
        """Boolean (N, N): True where the cell has a value (MEASURED or SYMMETRY)."""
        return (self.state == CellState.MEASURED) | (self.state == CellState.SYMMETRY)

    @property
    def empty(self) -> np.ndarray:
        """Boolean (N, N): True where the cell is structurally empty (value 0, never data)."""
        return self.state == CellState.EMPTY

    def fraction(self, state: CellState) -> float:
        """Fraction of the N² cells in ``state``."""
        return float(np.count_nonzero(self.state == state)) / self.state.size

    @classmethod
    def from_samples(cls, resolution: int, phi_i_deg: npt.ArrayLike, theta_i_deg: npt.ArrayLike,
                     phi_o_deg: npt.ArrayLike, theta_o_deg: npt.ArrayLike, values: npt.ArrayLike, *,
                     variances: npt.ArrayLike | None = None, isotropic: bool = False, reciprocal: bool = False,
                     max_zenith_deg: float = 90.0, parametrization: str | Parametrization = "standard") -> "BRDFMatrix":
        """Bin scattered readings into the N×N cells and fill the rest from symmetries.

        Parameters
        ----------
        resolution : int
            R; the grid has N = R² cells per direction.
        phi_i_deg, theta_i_deg, phi_o_deg, theta_o_deg : array_like (S,)
            Light and view directions of each sample [deg]: φ any finite angle (taken mod
            360), θ in [0, ``max_zenith_deg``] (θ = max goes into the last cell).
        values : array_like (S,)
            f_r readings [1/sr], finite. One channel; bin RGB channel by channel.
        variances : array_like (S,), optional
            Per-sample variances [(1/sr)²], finite and >= 0. Without them the variance
            of a cell comes from the spread of its samples.
        isotropic : bool
            Declare f_r invariant under a common rotation about n: cell
            (r1, r2, r3, r4) ≡ (r1 + s, r2, r3 + s, r4) mod R. Exact on this grid because
            the φ cells are uniform, so a shift by s cells is a rotation by s·360°/R.
        reciprocal : bool
            Declare Helmholtz reciprocity: cell (k, l) ≡ (l, k).
        max_zenith_deg : float
            Upper θ edge of the grid [deg], in (0, 90].
        parametrization : str or Parametrization
            The cells samples are binned into: "standard" (ωi, ωo) or "half-diff" (ωh, ωd;
            isotropy shifts φh, reciprocity shifts φd by 180°, used for an even R).

        Returns
        -------
        BRDFMatrix
            Cells with samples are MEASURED (their own mean; a measured cell is never
            overwritten by symmetry); empty cells whose symmetry class holds measured
            cells get the pooled mean of all those samples (SYMMETRY); structurally empty
            cell pairs are EMPTY (value 0) — those whose centre lies outside the domain and
            into which no sample falls (a cell beside the domain's edge with samples is
            MEASURED); the rest are MISSING (NaN).

        Raises
        ------
        ValueError
            On mismatched shapes, non-finite values or angles, θ outside
            [0, max_zenith_deg], negative variances (each naming the count and the first
            offending sample).
        """
        grid = grid_for(resolution, max_zenith_deg)
        R, n = grid.resolution, grid.size
        arrays = checked_samples("BRDFMatrix.from_samples", phi_i_deg, theta_i_deg, phi_o_deg, theta_o_deg, values,
                                 variances=variances, max_zenith_deg=max_zenith_deg, within="the grid")
        k = _cells(grid, arrays["phi_i_deg"], arrays["theta_i_deg"], max_zenith_deg)
        l = _cells(grid, arrays["phi_o_deg"], arrays["theta_o_deg"], max_zenith_deg)
        p = get_parametrization(parametrization)
        valid = p.valid(R, max_zenith_deg).reshape(-1)
        x = arrays["values"]
        if p.name != "standard":  # the same checks, then the pair's cells in this parametrization
            wi = spherical_to_vector(np.radians(arrays["theta_i_deg"]), np.radians(arrays["phi_i_deg"]))
            wo = spherical_to_vector(np.radians(arrays["theta_o_deg"]), np.radians(arrays["phi_o_deg"]))
            k, l = p.cells(wi, wo, R, max_zenith_deg)
        cell = k * n + l  # flat index into the N×N matrix
        keep = (k >= 0) & (l >= 0)
        if not keep.all():
            log.info("BRDFMatrix.from_samples: %d of %d samples lie off the %s grids and are left out",
                     int((~keep).sum()), keep.size, p.name)
            cell, x = cell[keep], x[keep]
            if variances is not None:
                arrays["variances"] = arrays["variances"][keep]
        cnt = np.bincount(cell, minlength=n * n)
        valid = valid | (cnt > 0)  # a cell beside the domain's edge whose centre lies outside, but with data
        total = np.bincount(cell, weights=x, minlength=n * n)
        measured = cnt > 0
        mean, m2 = (a[:, 0] for a in binned_mean_and_m2(cell, x[:, None], cnt))
        vsum = np.bincount(cell, weights=arrays["variances"], minlength=n * n) if variances is not None else None
        var = variance_of_mean(cnt, m2, vsum)

        values_out, count_out, var_out = mean, cnt.astype(np.int64), var
        state = np.where(measured, CellState.MEASURED, CellState.MISSING).astype(np.uint8)
        if isotropic or reciprocal:
            cls_id, n_cls = p.symmetry_classes(R, isotropic, reciprocal)
            c_cnt = np.bincount(cls_id, weights=cnt, minlength=n_cls)
            c_mean = np.divide(np.bincount(cls_id, weights=total, minlength=n_cls), c_cnt,
                               out=np.zeros(n_cls), where=c_cnt > 0)
            # Pooled spread: within-cell M2 plus each cell's offset from the class mean.
            dev = np.where(measured, mean - c_mean[cls_id], 0.0)
            c_m2 = np.bincount(cls_id, weights=m2 + cnt * dev * dev, minlength=n_cls)
            c_vsum = np.bincount(cls_id, weights=vsum, minlength=n_cls) if vsum is not None else None
            c_var = variance_of_mean(c_cnt, c_m2, c_vsum)
            fill = ~measured & (c_cnt[cls_id] > 0) & valid
            values_out = np.where(fill, c_mean[cls_id], mean)
            count_out = np.where(fill, c_cnt[cls_id], cnt).astype(np.int64)
            var_out = np.where(fill, c_var[cls_id], var)
            state[fill] = CellState.SYMMETRY
        values_out = np.where(valid, values_out, 0.0)
        state[~valid] = CellState.EMPTY
        result = cls(R, float(max_zenith_deg), values_out.reshape(n, n), count_out.reshape(n, n),
                     var_out.reshape(n, n), state.reshape(n, n), bool(isotropic), bool(reciprocal), p.name)
        log.info("BRDFMatrix.from_samples: %d samples into R=%d (%s): %.1f%% measured, %.1f%% symmetry, %.1f%% missing"
                 "%s", x.size, R, p.name, 100 * result.fraction(CellState.MEASURED),
                 100 * result.fraction(CellState.SYMMETRY), 100 * result.fraction(CellState.MISSING),
                 f", {100 * result.fraction(CellState.EMPTY):.1f}% structurally empty" if (~valid).any() else "")
        return result


def _cells(grid: HemisphereGrid, phi_deg: npt.NDArray[np.float64], theta_deg: npt.NDArray[np.float64],
           max_zenith_deg: float) -> npt.NDArray[np.int64]:
    """Sequential cell index of each (φ, θ) [deg], θ in [0, ``max_zenith_deg``] (checked_samples)."""
    R = grid.resolution
    zmax = float(max_zenith_deg)
    # Binning in degrees with the same uniform edges as HemisphereGrid (0 … max, 0 … 360).
    r2 = np.minimum(np.floor(theta_deg / zmax * R).astype(np.int64), R - 1)
    r1 = np.floor(np.mod(phi_deg, 360.0) / 360.0 * R).astype(np.int64) % R  # mod can round up to 360.0
    return R * r1 + r2

