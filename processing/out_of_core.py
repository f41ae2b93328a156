"""Factorizing matrices larger than memory: dask.array's randomized SVD.

At R = 240 the N×N matrix is 26 GB — more than this machine holds, and more than
:func:`processing.factorize.factorize` (which needs M in memory) can take. Here the matrix is
a chunked :mod:`dask.array` built block by block (from an analytic model with
:func:`model_matrix`, or any dask array), and ``dask.array.linalg.svd_compressed`` (Halko et
al.'s randomized range finder with power iterations, the same algorithm as
``method="randomized"``) reads it a few times, block by block; the relative error is computed
the same way, blockwise. Memory: a few blocks plus N×(J + oversampling) floats.

dask is optional (``pip install 'gonio[cluster]'``) and imported here only.
"""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np

from .factorize import Factorization
from .matrix import grid_for

log = logging.getLogger(__name__)


def _dask() -> Any:
    try:
        import dask.array as da
    except ImportError:
        raise ValueError("out-of-core factorization needs dask: pip install 'gonio[cluster]'") from None
    return da


def model_matrix(model: Any, resolution: int, *, max_zenith_deg: float = 90.0, block_rows: int = 1024) -> Any:
    """A lazily evaluated dask array (N, N) of ``model`` on the hemisphere cells (single channel).

    Each block of ``block_rows`` rows is computed when dask needs it, never the whole matrix.
    """
    da = _dask()
    from dask import delayed

    grid = grid_for(resolution, max_zenith_deg)
    dirs = grid.directions()
    n = grid.size

    def block(r0: int, r1: int) -> np.ndarray:
        f = model.eval(dirs[r0:r1, None, :], dirs[None, :, :])
        if f.ndim == 3:
            raise ValueError("model_matrix: a model with channels; factorize one channel at a time")
        return np.asarray(f, dtype=np.float64)

    blocks = [da.from_delayed(delayed(block)(r0, min(r0 + block_rows, n)), shape=(min(r0 + block_rows, n) - r0, n),
                              dtype=np.float64) for r0 in range(0, n, block_rows)]
    return da.concatenate(blocks, axis=0)


def factorize_out_of_core(matrix: Any, terms: int, *, power_iterations: int = 3, oversampling: int = 10,
                          seed: int = 0) -> Factorization:
    """Rank-J factorization of a dask array (or anything dask.array.asarray takes) without
    ever holding it whole. Returns the same :class:`~processing.factorize.Factorization` as
    :func:`~processing.factorize.factorize` (method "randomized-dask")."""
    da = _dask()
    x = da.asarray(matrix)
    if x.ndim != 2:
        raise ValueError(f"factorize_out_of_core: expected a matrix (N, N'), got shape {x.shape}")
    if not 1 <= terms <= min(x.shape):
        raise ValueError(f"factorize_out_of_core: terms {terms} must lie in [1, {min(x.shape)}]")
    if x.chunks[1] != (x.shape[1],):  # svd_compressed wants the columns whole in each block
        x = x.rechunk({1: -1})
    t0 = time.perf_counter()
    u, s, vt = da.linalg.svd_compressed(x, k=terms, n_power_iter=power_iterations, n_oversamples=oversampling,
                                        seed=seed, compute=False)
    u, s, vt = da.compute(u, s, vt)
    g, h = u * np.sqrt(s), vt.T * np.sqrt(s)
    # ‖M − g hᵀ‖² = ‖M‖² − 2 tr(hᵀ Mᵀ g) + ‖gᵀg ∘ hᵀh‖, blockwise over the rows of M
    norm2, cross = da.compute((x * x).sum(), (x @ h * g).sum())
    resid2 = norm2 - 2.0 * cross + float(np.sum((g.T @ g) * (h.T @ h)))
    rel = 0.0 if norm2 == 0 else float(np.sqrt(max(resid2, 0.0) / norm2))
    seconds = time.perf_counter() - t0
    log.info("factorize_out_of_core: J=%d on %dx%d in %.2f s, relative error %.4g", terms, *x.shape, seconds, rel)
    return Factorization(g, h, s, rel, seconds, "randomized-dask", terms)
