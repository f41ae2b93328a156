"""The trade-off study's error metrics: the validation set, the matrix's bilinear lookup, and
the cosine-weighted relative L2 error on it, on a reference grid and at the cells.

The definitions, in full, are the notes of :mod:`acquisition.study.tradeoff` (which re-exports
these functions); they live apart so that the study's loop and its table stay readable.
"""

from __future__ import annotations

import numpy as np

from processing.matrix import BRDFMatrix, brdf_matrix, grid_for
from processing.product_error import DEFAULT_PAIRS, DEFAULT_SEED, weighted_relative_error
from processing.product_error import validation_pairs as validation_pairs  # re-exported (acquisition.study.tradeoff)

#: The validation set (processing.product_error): M pairs and their seed.
DEFAULT_VALIDATION_PAIRS = DEFAULT_PAIRS
DEFAULT_VALIDATION_SEED = DEFAULT_SEED


def bilinear_weights(resolution: int, max_zenith_deg: float, directions) -> np.ndarray:
    """P (M, N): bilinear weights of each direction (M, 3) on the R-grid's cell centres.

    φ is periodic, θ clamped to the first and last centres (as TextureBRDF "bilinear");
    each row sums to 1. Directions must lie on the grid (θ <= max zenith).
    """
    cells, weights = _stencil(resolution, max_zenith_deg, directions)
    P = np.zeros((len(cells), grid_for(resolution, max_zenith_deg).size))
    rows = np.repeat(np.arange(len(cells)), 4)
    np.add.at(P, (rows, cells.ravel()), weights.ravel())  # add.at: R = 1 or 2 maps two corners onto one cell
    return P


def _stencil(resolution: int, max_zenith_deg: float, directions, grid=None) -> tuple[np.ndarray, np.ndarray]:
    """The four cells (M, 4) and bilinear weights (M, 4) of each direction (:func:`bilinear_weights`);
    on ``grid`` (a HemisphereGrid: θ in its own spacing's units, e.g. √θ) in place of the R-grid."""
    g = grid if grid is not None else grid_for(resolution, max_zenith_deg)
    return g.lookup(np.asarray(directions, dtype=np.float64), "bilinear")  # the renderer-side lookup's own stencil


def matrix_lookup(matrix: BRDFMatrix, wi, wo) -> np.ndarray:
    """f̂ (M,): the measured matrix bilinearly interpolated at the pairs (ωi, ωo), each (M, 3);
    MISSING stencil cells dropped and the rest renormalized, NaN where the whole stencil is
    missing (acquisition.study.tradeoff notes).

    A matrix in another parametrization (``"half-diff"``) is interpolated the same way in its
    own row and column vectors — (ωh, ωd) of each pair on its (√θh, φh) and (θd, φd) grids —
    which is the rule for a half-diff design; pairs off its domain (beyond the zenith limit)
    have no estimate."""
    if matrix.parametrization != "standard":
        from processing.parametrization import get_parametrization

        p = get_parametrization(matrix.parametrization)
        rg, cg = p.grids(matrix.resolution, matrix.max_zenith_deg)
        rw, cw = p.from_pairs(np.asarray(wi, dtype=np.float64), np.asarray(wo, dtype=np.float64))
        ci, pi = _stencil(matrix.resolution, matrix.max_zenith_deg, rw, rg)
        co, po = _stencil(matrix.resolution, matrix.max_zenith_deg, cw, cg)
    else:
        ci, pi = _stencil(matrix.resolution, matrix.max_zenith_deg, wi)
        co, po = _stencil(matrix.resolution, matrix.max_zenith_deg, wo)
    a, b = ci[:, :, None], co[:, None, :]  # (M, 4, 4) stencil of the pair
    w = pi[:, :, None] * po[:, None, :] * matrix.mask[a, b]
    num = np.sum(w * np.where(matrix.mask[a, b], matrix.values[a, b], 0.0), axis=(1, 2))
    den = np.sum(w, axis=(1, 2))
    return np.divide(num, den, out=np.full(num.shape, np.nan), where=den > 0)


def truth_at(model, wi, wo) -> np.ndarray:
    """f_r^true (M,) at the pairs, the mean over channels (a photocell has one band)."""
    f = np.asarray(model.eval(np.asarray(wi, dtype=float), np.asarray(wo, dtype=float)), dtype=np.float64)
    return f.mean(axis=-1) if f.ndim == 2 else f


def validation_error(estimate, truth, wi) -> tuple[float, float]:
    """(error, coverage) of estimates (M,) against the truth (M,) at the validation pairs
    whose incoming directions are ``wi`` (M, 3): weights cos²θi, pairs without an estimate
    (NaN) left out (acquisition.study.tradeoff notes)."""
    cos_i = np.asarray(wi, dtype=np.float64)[:, 2]
    return weighted_relative_error(np.asarray(estimate, dtype=np.float64), np.asarray(truth, dtype=np.float64),
                                   cos_i**2)


def _weights(grid) -> np.ndarray:
    """W_ab = Ω_a Ω_b cos²θi_a on a grid's cell centres (N, N)."""
    om = grid.solid_angles()
    cos_i = grid.directions()[:, 2]
    return (om * cos_i**2)[:, None] * om[None, :]


def reconstruction_error(matrix: BRDFMatrix, truth_reference, reference_resolution: int) -> tuple[float, float]:
    """(error, coverage) of a measured matrix against the truth on the reference grid.

    Parameters
    ----------
    matrix : BRDFMatrix
        Measured, symmetry-filled; MISSING cells are dropped from the stencils.
    truth_reference : ndarray (N_ref, N_ref)
        f_r^true at the reference grid's cell-centre pairs [1/sr] (same max zenith).
    reference_resolution : int
        R_ref.
    """
    ref = grid_for(reference_resolution, matrix.max_zenith_deg)
    if matrix.parametrization != "standard":  # the lookup in the matrix's own vectors at every reference pair
        d = ref.directions()
        n = len(d)
        est = matrix_lookup(matrix, np.repeat(d, n, axis=0), np.tile(d, (n, 1))).reshape(n, n)
        return weighted_relative_error(est, np.asarray(truth_reference, dtype=np.float64), _weights(ref))
    P = bilinear_weights(matrix.resolution, matrix.max_zenith_deg, ref.directions())
    V = matrix.mask.astype(np.float64)
    num = P @ (np.where(matrix.mask, matrix.values, 0.0)) @ P.T
    den = P @ V @ P.T
    est = np.divide(num, den, out=np.full(num.shape, np.nan), where=den > 0)
    return weighted_relative_error(est, np.asarray(truth_reference, dtype=np.float64), _weights(ref))


def cell_error(matrix: BRDFMatrix, truth_cells) -> float:
    """The same metric at the coarse cell centres, over MEASURED and SYMMETRY cells.

    In another parametrization (half-diff) the weights are Ω_row Ω_col cos²θi of each cell
    pair's centre (its ωi), over the cell pairs that are not structurally empty."""
    est = np.where(matrix.mask, matrix.values, np.nan)
    if matrix.parametrization != "standard":
        from processing.parametrization import get_parametrization

        p = get_parametrization(matrix.parametrization)
        wi, _, valid = p.centres(matrix.resolution, matrix.max_zenith_deg)
        om_r, om_c = p.solid_angles(matrix.resolution, matrix.max_zenith_deg)
        w = np.where(valid, om_r[:, None] * om_c[None, :] * np.clip(wi[..., 2], 0.0, None) ** 2, 0.0)
        est = np.where(valid, est, np.nan)
        return weighted_relative_error(est[valid], np.asarray(truth_cells, dtype=np.float64)[valid], w[valid])[0]
    return weighted_relative_error(est, np.asarray(truth_cells, dtype=np.float64), _weights(matrix.grid))[0]


def truth_table(model, resolution: int, max_zenith_deg: float, parametrization: str = "standard") -> np.ndarray:
    t = brdf_matrix(model, resolution, parametrization=parametrization, max_zenith_deg=max_zenith_deg)
    return t.mean(axis=0) if t.ndim == 3 else t  # a photocell sees the mean over channels
