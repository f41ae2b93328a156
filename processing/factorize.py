"""Low-rank factorization of BRDF matrices into texture pairs (slides 12.4.2; Kautz & McCool 1999).

``M ≈ g @ h.T = Σ_j g_j h_jᵀ`` with g, h of shape (N, J): g_j(ωi) and h_j(ωo) are the
textures of term j. Conventions, identical for every method:

- **Where σ goes:** g_j = √σ_j u_j and h_j = √σ_j v_j (σ split evenly), so both textures
  carry the same units (√(1/sr)) and similar magnitudes — good for float32 storage — and a
  reciprocal (symmetric, positive semi-definite) matrix gives g ≈ h.
- **Signs:** each pair is flipped so that Σ u_j > 0 (the leading BRDF texture comes out
  positive instead of randomly signed); the product g_j h_jᵀ is unaffected.
- **Order:** terms sorted by σ_j, largest first.

Methods (``method``):

- ``"svd"``: full LAPACK SVD (``gesdd``, falling back to ``gesvd``), O(N³).
- ``"randomized"``: randomized subspace iteration (Halko, Martinsson & Tropp 2011,
  Alg. 4.4): Gaussian test matrix of J + ``oversampling`` columns, ``power_iterations``
  passes with QR re-orthonormalization after every product, O(N² (J + p) q).
- ``"lanczos"``: ``scipy.sparse.linalg.svds`` (ARPACK, or PROPACK via
  ``lanczos_solver``), a truncated iterative solver.

With a ``mask`` (True = measured cell) that hides cells, the matrix is *completed*:
regularized alternating least squares fitted to the measured cells only (``"als"``; the
``method`` then computes the seeded spectral initial guess). ``nonnegative=True`` gives
non-negative factors by hierarchical ALS (``"hals"``, Cichocki & Phan 2009), with or
without a mask. ``log_domain=True`` factorizes log(M + ε) instead (see :func:`log_epsilon`);
the relative error is always reported in the linear domain.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable

import numpy as np
import numpy.typing as npt
import scipy.linalg

from .completion import Solved, als, flip_signs, hals

if TYPE_CHECKING:
    from .matrix import BRDFMatrix

__all__ = ["Factorization", "factorize", "log_epsilon", "METHODS"]

log = logging.getLogger(__name__)

METHODS = ("svd", "randomized", "lanczos")

#: ε = LOG_EPSILON_FRACTION × median of the positive measured values. A BRDF matrix is
#: mostly diffuse floor, so the median is the floor: log(M + ε) keeps relative precision
#: down to 0.1 % of typical values and stays finite at exact zeros (kd = 0 off the lobe).
LOG_EPSILON_FRACTION = 1e-3

#: exp() argument cap when going back from the log domain: exp(700) ≈ 1e304 is finite;
#: only a diverged completion could reach it, and it must not turn into inf.
_LOG_MAX = 700.0

#: Default stopping tolerances of the iterative solvers (see factorize's ``tol``).
_DEFAULT_TOL = {"als": 1e-8, "hals": 1e-6}

#: Cells per block when forming g @ h.T for the error (bounds the N² temporaries to 64 MB).
_CELLS_PER_BLOCK = 2**23


@dataclass(frozen=True, eq=False)
class Factorization:
    """A rank-J factorization ``M ≈ g @ h.T`` (or log(M + ε) ≈ g @ h.T).

    Attributes
    ----------
    g, h : ndarray (N, J) and (N', J), float64
        Light (ωi) and view (ωo) textures, g_j = √σ_j u_j, h_j = √σ_j v_j.
    singular_values : ndarray (J,)
        σ_j, descending. For "svd", "randomized", "lanczos" and "als" the singular values
        of g @ h.T itself (for "als" of the completed matrix); for "hals" the term weights
        ‖g_j‖ ‖h_j‖ (non-negative terms are not orthogonal).
    relative_error : float
        ‖M − M̂‖_F / ‖M‖_F over the measured cells (all cells without a mask), in the
        linear domain. Defined as 0 when M and M̂ are both 0 there.
    seconds : float
        Wall time of the factorization [s].
    method : str
        The algorithm run: "svd", "randomized", "lanczos", "als" or "hals".
    terms : int
        J.
    domain : {"linear", "log"}
        "log": g @ h.T approximates log(M + epsilon).
    epsilon : float
        ε of the log domain [1/sr]; 0 in the linear domain.
    init_method : str or None
        SVD method of the spectral initial guess ("als", "hals").
    iterations : int
        Sweeps of the iterative solvers (0 for direct ones).
    converged : bool
        Whether the iterative solver met its tolerance before the iteration cap.
    spectrum : ndarray or None
        All singular values computed ("svd": min(N, N') of them), else None.
    unmeasured : (int, int)
        Rows and columns that hold no measured cell and are not structurally empty
        throughout (only with ``empty``): they get zero textures, as the empty ones do.
    """

    g: np.ndarray
    h: np.ndarray
    singular_values: np.ndarray
    relative_error: float
    seconds: float
    method: str
    terms: int
    domain: str = "linear"
    epsilon: float = 0.0
    init_method: str | None = None
    iterations: int = 0
    converged: bool = True
    spectrum: np.ndarray | None = None
    unmeasured: tuple[int, int] = (0, 0)

    def reconstruct(self, rows: np.ndarray | None = None, cols: np.ndarray | None = None) -> np.ndarray:
        """M̂ in the linear domain [1/sr], optionally for index arrays ``rows`` × ``cols``."""
        g = self.g if rows is None else self.g[rows]
        h = self.h if cols is None else self.h[cols]
        return _to_linear(g @ h.T, self.domain, self.epsilon)

    def at(self, rows: npt.ArrayLike, cols: npt.ArrayLike) -> np.ndarray:
        """M̂[rows[s], cols[s]] [1/sr] for index arrays of one shape (cell pairs, not their
        outer product), in the linear domain."""
        rows, cols = np.asarray(rows), np.asarray(cols)
        return _to_linear(np.einsum("...j,...j->...", self.g[rows], self.h[cols]), self.domain, self.epsilon)


def log_epsilon(values: npt.ArrayLike, mask: np.ndarray | None = None) -> float:
    """The default ε of the log domain: :data:`LOG_EPSILON_FRACTION` × median positive value.

    With no positive measured value (an all-zero matrix) ε = 1: then log(M + 1) = 0 and the
    zero factors reconstruct exactly 0.
    """
    v = np.asarray(values, dtype=np.float64)
    v = v[mask] if mask is not None else v.ravel()
    pos = v[v > 0]
    return float(LOG_EPSILON_FRACTION * np.median(pos)) if pos.size else 1.0


def factorize(matrix: "npt.ArrayLike | BRDFMatrix", terms: int | None, *, method: str = "svd",
              mask: npt.ArrayLike | None = None, empty: npt.ArrayLike | None = None, empty_as: str = "zeros",
              seed: int = 0, target_error: float | None = None,
              nonnegative: bool = False, log_domain: bool = False, epsilon: float | None = None,
              oversampling: int = 10, power_iterations: int = 3, lanczos_solver: str = "arpack",
              regularization: float = 1e-6, tol: float | None = None,
              max_iter: int = 1000) -> Any:  # Factorization, or a tuple of them for a stack (Returns)
    """Factorize a BRDF matrix into J texture pairs, M ≈ g @ h.T.

    Parameters
    ----------
    matrix : array_like (N, N') or (C, N, N'), or BRDFMatrix
        f_r [1/sr]. A channel stack (C, N, N') (the layout of
        :func:`processing.matrix.brdf_matrix`) is factorized channel by channel. A
        :class:`processing.matrix.BRDFMatrix` brings its own mask (its non-MISSING cells).
    terms : int or None
        J, in [1, min(N, N')]. Terms beyond the numerical rank are allowed and come back
        with σ ≈ 0; more than min(N, N') is an error (no rank-J factorization exists).
        None: choose by ``target_error``; with both, ``terms`` caps the search.
    method : {"svd", "randomized", "lanczos"}
        See the module notes. With a mask or ``nonnegative`` it computes the initial guess.
    mask : array_like of bool (N, N') or (C, N, N'), optional
        True where the cell was measured. Cells outside it are ignored (they may hold NaN).
    empty : array_like of bool (N, N'), optional
        True where the cell is structurally empty (no direction pair of the domain maps
        there, :mod:`processing.parametrization`): it never counts in the error, and rows or
        columns that are empty throughout get zero textures. A BRDFMatrix brings its own
        (its EMPTY cells).
    empty_as : {"zeros", "unknown"}
        What the fit makes of the empty cells. "zeros": the BRDF's extension by 0, so a
        matrix complete but for them goes to the direct method as it is (plain SVD; the
        jagged edge of the domain costs terms). "unknown": left out of the fit like
        unmeasured cells (the completion, ``"als"``: fewer terms for the same error, at the
        cost of its iterations). With unmeasured cells the completion runs anyway and leaves
        them out.
    seed : int
        Seed of every random choice (randomized test matrix, ARPACK start vector, ALS init).
    target_error : float, optional
        With ``terms=None``: the smallest J whose relative error is <= target_error. For
        "svd" in the linear domain read off the singular values (Eckart–Young:
        √(Σ_{i>J} σ_i²)/‖M‖); otherwise J = 1, 2, 4, … until met, then bisection (which
        assumes the error does not grow with J).
    nonnegative : bool
        Non-negative g and h (textures without negative lobes), by HALS.
    log_domain : bool
        Factorize log(M + ε); reconstruct with exp(g @ h.T) − ε.
    epsilon : float, optional
        ε for ``log_domain`` [1/sr], > 0; default :func:`log_epsilon`.
    oversampling, power_iterations : int
        p and q of "randomized" (defaults p = 10, q = 3; see benchmarks/bench_factorize.py).
    lanczos_solver : {"arpack", "propack"}
        Back end of "lanczos". ARPACK takes at most min(N, N') − 1 terms.
    regularization : float
        Ridge weight of the completion and HALS, relative to the Frobenius norm of the
        measured cells of what is factorized (M, or log(M + ε)): λ = regularization·‖X_Ω‖_F.
        The default only keeps rows with fewer than J measured cells well posed (their
        factor becomes the minimum-norm fit); it biases σ by ~1e-6 relative. Raise it
        against noise when much of the matrix is missing.
    tol, max_iter : float or None, int
        Iterative solvers stop when the objective falls by less than ``tol`` (relative) in a
        sweep, or after ``max_iter`` sweeps (logged as a warning, ``converged=False``).
        Default tol: 1e-8 for "als" (linear convergence, a few dozen sweeps), 1e-6 for
        "hals" (non-negative factorization creeps: the last 1e-6 of objective takes
        thousands of sweeps and moves the error by ~1e-5 relative).

    Returns
    -------
    Factorization, or tuple of Factorization (one per channel) for a (C, N, N') stack.

    Raises
    ------
    ValueError
        Unknown method; terms out of range; NaN/inf in measured cells (with their count
        and positions); a mask that leaves a row or column without measured cells or has
        fewer measured cells than the J(N + N' − J) unknowns of a rank-J matrix; log domain
        with M + ε <= 0; a target error no J reaches.
    """
    if hasattr(matrix, "values") and hasattr(matrix, "state"):  # a BRDFMatrix (or one alike)
        bm: Any = matrix
        own_empty = np.asarray(bm.empty)
        own = np.asarray(bm.mask) | own_empty
        mask = own if mask is None else own & _as_mask(mask, own.shape)
        empty = own_empty if empty is None else own_empty | _as_mask(empty, own.shape)
        matrix = bm.values
    m = np.asarray(matrix, dtype=np.float64)
    if empty_as not in ("zeros", "unknown"):
        raise ValueError(f"factorize: empty_as must be 'zeros' or 'unknown', got {empty_as!r}")
    if empty is not None:
        empty = _as_mask(empty, m.shape[-2:])
        if not empty.any():
            empty = None
    opts: dict[str, Any] = dict(method=method, empty=empty, empty_as=empty_as, seed=seed, target_error=target_error,
                                nonnegative=nonnegative, log_domain=log_domain, epsilon=epsilon,
                                oversampling=oversampling, power_iterations=power_iterations,
                                lanczos_solver=lanczos_solver, regularization=regularization, tol=tol,
                                max_iter=max_iter)
    if m.ndim == 3:
        masks = [None] * m.shape[0] if mask is None else \
            list(np.broadcast_to(_as_mask(mask, m.shape[-2:], stack=m.shape), m.shape))
        return tuple(_factorize_2d(m[c], terms, mask=masks[c], **opts) for c in range(m.shape[0]))
    if m.ndim != 2:
        raise ValueError(f"factorize: expected a matrix (N, N') or a channel stack (C, N, N'), got shape {m.shape}")
    return _factorize_2d(m, terms, mask=None if mask is None else _as_mask(mask, m.shape), **opts)


def _as_mask(mask: npt.ArrayLike, shape: tuple[int, ...], stack: tuple[int, ...] | None = None) -> np.ndarray:
    mk = np.asarray(mask)
    if mk.dtype != np.bool_:
        raise ValueError(f"factorize: mask must be a boolean array (True = measured cell), got dtype {mk.dtype}")
    if mk.shape != tuple(shape) and (stack is None or mk.shape != tuple(stack)):
        raise ValueError(f"factorize: mask has shape {mk.shape}; expected {tuple(shape)}"
                         + (f" or {tuple(stack)}" if stack is not None else ""))
    return mk


def _factorize_2d(m: np.ndarray, terms: int | None, *, method: str, mask: np.ndarray | None, empty: np.ndarray | None,
                  empty_as: str, seed: int, target_error: float | None, nonnegative: bool, log_domain: bool,
                  epsilon: float | None, oversampling: int, power_iterations: int, lanczos_solver: str,
                  regularization: float, tol: float | None, max_iter: int) -> Factorization:
    t0 = time.perf_counter()
    if method not in METHODS:
        raise ValueError(f"factorize: method must be one of {', '.join(METHODS)}; got {method!r}")
    if lanczos_solver not in ("arpack", "propack"):
        raise ValueError(f"factorize: lanczos_solver must be 'arpack' or 'propack', got {lanczos_solver!r}")
    if nonnegative and log_domain:
        raise ValueError("factorize: nonnegative and log_domain cannot be combined (log-domain factors are signed "
                         "by nature, and exp(g·h) − ε is never below −ε anyway)")
    rank_max = min(m.shape)
    if terms is not None:
        if isinstance(terms, bool) or not isinstance(terms, (int, np.integer)) or terms < 1:
            raise ValueError(f"factorize: terms must be an integer >= 1 (or None with target_error), got {terms!r}")
        if terms > rank_max:
            raise ValueError(f"factorize: terms={terms} exceeds min(N, N') = {rank_max}, the largest possible rank of "
                             f"a {m.shape[0]}×{m.shape[1]} matrix; ask for at most {rank_max}")
    elif target_error is None:
        raise ValueError("factorize: give terms, or terms=None together with target_error")
    if target_error is not None and not (np.isfinite(target_error) and target_error >= 0):
        raise ValueError(f"factorize: target_error must be a finite relative error >= 0, got {target_error!r}")
    for name, v, least in (("oversampling", oversampling, 0), ("power_iterations", power_iterations, 0),
                           ("max_iter", max_iter, 1)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < least:
            raise ValueError(f"factorize: {name} must be an integer >= {least}, got {v!r}")
    if tol is None:
        tol = _DEFAULT_TOL["hals" if nonnegative else "als"]
    if not (np.isfinite(regularization) and regularization >= 0) or not (np.isfinite(tol) and tol >= 0):
        raise ValueError(f"factorize: regularization and tol must be finite and >= 0, got {regularization!r}, {tol!r}")

    scored = None  # the cells the error counts (None: every cell)
    blank = None if empty is None else (empty if mask is None else empty | ~mask)  # no value to fit there
    if empty is not None and blank is not None and (blank.all(axis=1).any() or blank.all(axis=0).any()):
        # whole rows / columns outside the domain, or beside its edge with no sample: their
        # textures are 0 (nothing could say otherwise); factorize the rest
        rows, cols = ~blank.all(axis=1), ~blank.all(axis=0)
        if not rows.any():
            raise ValueError("factorize: every cell is structurally empty or unmeasured; nothing to factorize")
        lost = int((~rows & ~empty.all(axis=1)).sum()), int((~cols & ~empty.all(axis=0)).sum())
        if any(lost):
            log.info("factorize: %d row(s) and %d column(s) have no measured cell beside the empty ones: zero "
                     "textures there", *lost)
        sub = _factorize_2d(m[np.ix_(rows, cols)],
                            None if terms is None else min(int(terms), int(min(rows.sum(), cols.sum()))),
                            method=method, mask=None if mask is None else mask[np.ix_(rows, cols)],
                            empty=empty[np.ix_(rows, cols)], empty_as=empty_as, seed=seed, target_error=target_error,
                            nonnegative=nonnegative, log_domain=log_domain, epsilon=epsilon, oversampling=oversampling,
                            power_iterations=power_iterations, lanczos_solver=lanczos_solver,
                            regularization=regularization, tol=tol, max_iter=max_iter)
        g = np.zeros((m.shape[0], sub.terms))
        h = np.zeros((m.shape[1], sub.terms))
        g[rows], h[cols] = sub.g, sub.h
        if sub.domain == "log":  # exp(0) − ε = 1 − ε off the domain: harmless, never scored, but say 0 there
            g[~rows] = h[~cols] = 0.0
        from dataclasses import replace

        return replace(sub, g=g, h=h, seconds=time.perf_counter() - t0, unmeasured=lost)
    if empty is not None:
        m = np.where(empty, 0.0, m)  # structurally empty: 0 whatever was stored there
        observed = ~empty if mask is None else mask & ~empty
        if not observed.any():
            raise ValueError("factorize: every cell is structurally empty; nothing to factorize")
        scored = observed
        if empty_as == "unknown" or (mask is not None and not (mask | empty).all()):
            mask = observed  # a completion: the empty cells are not fitted
        else:
            mask = None  # complete but for the empty cells: the direct methods take the zeros
    if mask is not None and mask.all():
        mask = None
    if mask is not None and not mask.any():
        raise ValueError("factorize: the mask marks no cell as measured; nothing to factorize")
    if scored is None:
        scored = mask
    _check_finite(m, mask)
    mz = m if mask is None else np.where(mask, m, 0.0)  # zero-filled: unmeasured cells can hold NaN

    eps = 0.0
    x = mz
    if log_domain:
        eps = log_epsilon(mz, mask) if epsilon is None else float(epsilon)
        if not (np.isfinite(eps) and eps > 0):
            raise ValueError(f"factorize: epsilon must be finite and > 0 [1/sr], got {epsilon!r}")
        low = mz + eps <= 0 if mask is None else (mz + eps <= 0) & mask  # (an empty cell's 0 is > −ε)
        if low.any():
            raise ValueError(f"factorize: log_domain needs M + ε > 0 (ε = {eps:.3g}); {int(low.sum())} measured "
                             f"cell(s) are <= −ε, minimum {mz[low].min():.3g}; pass a larger epsilon")
        x = np.log(np.where(mask, mz + eps, 1.0)) if mask is not None else np.log(mz + eps)
    norm = float(np.linalg.norm(mz))  # empty cells hold 0: the norm is over the scored cells
    domain = "log" if log_domain else "linear"
    solver = "hals" if nonnegative else ("als" if mask is not None else method)
    ctx = _Context(x, mz, mask, domain, eps, norm, method, seed, oversampling, power_iterations, lanczos_solver,
                   regularization, tol, max_iter, scored)

    if not np.any(x):  # all-zero (in the domain factorized): exact zero factors, error 0
        j = 1 if terms is None else int(terms)
        z = np.zeros((m.shape[0], j)), np.zeros((m.shape[1], j)), np.zeros(j)
        result = _Result(*z, 0.0, 0, True, np.zeros(rank_max) if solver == "svd" else None)
    elif terms is not None and target_error is None:
        result = ctx.solve(solver, int(terms))
    else:
        assert target_error is not None  # terms=None without a target_error was refused above
        result = ctx.search(solver, rank_max if terms is None else int(terms), float(target_error))
    g, h, s = result.g, result.h, result.s
    if not (np.isfinite(g).all() and np.isfinite(h).all()):
        raise RuntimeError(f"factorize: {solver} produced non-finite factors for J={g.shape[1]}; the problem is too "
                           "ill-posed for this mask — raise regularization or lower terms")
    seconds = time.perf_counter() - t0
    out = Factorization(g, h, s, result.error, seconds, solver, g.shape[1], domain, eps,
                        None if solver in METHODS else method, result.iterations, result.converged, result.spectrum)
    log.info("factorize: %s J=%d on %dx%d%s%s: relative error %.3g in %.3g s", solver, out.terms, *m.shape,
             "" if mask is None else f" ({mask.mean():.0%} measured)", ", log domain" if log_domain else "",
             out.relative_error, seconds)
    return out


def _check_finite(m: np.ndarray, mask: np.ndarray | None) -> None:
    bad = ~np.isfinite(m)
    if mask is not None:
        bad &= mask
    if bad.any():
        where = ", ".join(f"({i}, {j})" for i, j in np.argwhere(bad)[:5])
        n_nan = int(np.isnan(m[bad]).sum())
        raise ValueError(f"factorize: the matrix has {int(bad.sum())} non-finite measured cell(s) ({n_nan} NaN, "
                         f"{int(bad.sum()) - n_nan} inf), e.g. (row, column) {where}; expected finite f_r — "
                         "mask them out (mask False there) or fill them")


@dataclass
class _Result:
    g: np.ndarray
    h: np.ndarray
    s: np.ndarray
    error: float
    iterations: int
    converged: bool
    spectrum: np.ndarray | None = None


@dataclass
class _Context:
    """Everything a fixed-J solve needs, so that the J search can call it repeatedly."""

    x: np.ndarray  # what is factorized: M or log(M + ε), zero-filled where unmeasured
    mz: np.ndarray  # M, zero-filled, for the linear-domain error
    mask: np.ndarray | None
    domain: str
    eps: float
    norm: float  # ‖M‖_F over the measured cells
    method: str
    seed: int
    oversampling: int
    power_iterations: int
    lanczos_solver: str
    regularization: float
    tol: float
    max_iter: int
    scored: np.ndarray | None = None  # the cells the error counts (None: all)
    _svd: tuple | None = None

    def full_svd(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self._svd is None:
            self._svd = _svd(self.x)
        return self._svd

    def truncated(self, a: np.ndarray, j: int, method: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Top-j singular triplets of ``a`` by ``method`` (sign-normalized, descending)."""
        if method == "svd":
            u, s, vt = self.full_svd() if a is self.x else _svd(a)
            return u[:, :j], s[:j], vt[:j]
        if method == "randomized":
            return _randomized(a, j, self.oversampling, self.power_iterations, self.seed)
        return _lanczos(a, j, self.lanczos_solver, self.seed)

    def error(self, g: np.ndarray, h: np.ndarray) -> float:
        return _relative_error(self.mz, self.scored, g, h, self.domain, self.eps, self.norm)

    def solve(self, solver: str, j: int) -> _Result:
        if solver in METHODS:
            u, s, vt = self.truncated(self.x, j, solver)
            g, h = u * np.sqrt(s), vt.T * np.sqrt(s)
            spectrum = self.full_svd()[1] if solver == "svd" else None
            return _Result(g, h, s, self.error(g, h), 0, True, spectrum)
        if self.mask is not None:
            _check_coverage(self.mask, j)
        obs = self.mask if self.mask is not None else None
        p = 1.0 if obs is None else float(obs.mean())
        u, s, vt = self.truncated(self.x / p if obs is not None else self.x, j, self.method)
        lam = self.regularization * float(np.linalg.norm(self.x))
        fn: Callable[..., Solved] = als if solver == "als" else hals  # "als" only with a mask
        g, h, s, its, ok = fn(self.x, obs, u, s, vt, lam, self.tol, self.max_iter, self.seed)
        if not ok:
            log.warning("factorize: %s did not reach tol=%g in %d sweeps (J=%d; relative error %.3g when it stopped)",
                        solver, self.tol, its, j, self.error(g, h))
        return _Result(g, h, s, self.error(g, h), its, ok)

    def search(self, solver: str, j_max: int, target: float) -> _Result:
        if self.mask is not None:
            j_max = min(j_max, _max_terms(self.mask))
        if solver == "svd" and self.domain == "linear" and self.scored is None:
            s = self.full_svd()[1]
            tail = np.sqrt(np.cumsum((s * s)[::-1])[::-1])  # tail[j] = √Σ_{i>=j} σ_i², no cancellation
            reached = np.flatnonzero(np.append(tail[1:], 0.0)[: j_max] <= target * self.norm)
            if reached.size == 0:
                raise ValueError(f"factorize: no J <= {j_max} reaches relative error {target:g} "
                                 f"(best {tail[j_max] / self.norm if j_max < s.size else 0.0:.3g})")
            return self.solve(solver, int(reached[0]) + 1)
        results = {}

        def run(j: int) -> bool:
            results[j] = self.solve(solver, j)
            return results[j].error <= target

        j, fail = 1, 0
        while not run(j):
            if j >= j_max:
                raise ValueError(f"factorize: no J <= {j_max} reaches relative error {target:g} with {solver} "
                                 f"(best {results[j].error:.3g} at J={j})")
            fail, j = j, min(2 * j, j_max)
        ok = j
        while ok - fail > 1:  # bisection between the last failure and the first success
            mid = (ok + fail) // 2
            ok, fail = (mid, fail) if run(mid) else (ok, mid)
        return results[ok]


def _max_terms(mask: np.ndarray) -> int:
    """Largest J with J(N + N' − J) <= measured cells (the unknowns of a rank-J matrix)."""
    n1, n2 = mask.shape
    obs = int(mask.sum())
    j = np.arange(1, min(n1, n2) + 1)
    ok = j * (n1 + n2 - j) <= obs
    return int(j[ok][-1]) if ok.any() else 0


def _check_coverage(mask: np.ndarray, j: int) -> None:
    for axis, what in ((1, "rows (light cells ωi)"), (0, "columns (view cells ωo)")):
        empty = np.flatnonzero(~mask.any(axis=axis))
        if empty.size:
            raise ValueError(f"factorize: {empty.size} of {mask.shape[1 - axis]} {what} have no measured cell "
                             f"(e.g. {empty[:5].tolist()}); nothing constrains their texture values — measure "
                             "them, declare a symmetry, or shrink the grid")
    obs, need = int(mask.sum()), j * (mask.shape[0] + mask.shape[1] - j)
    if obs < need:
        raise ValueError(f"factorize: the mask has {obs} measured cells, fewer than the {need} unknowns of a "
                         f"rank-{j} {mask.shape[0]}×{mask.shape[1]} matrix; lower terms (at most "
                         f"{_max_terms(mask)}) or measure more")


def _to_linear(a: np.ndarray, domain: str, eps: float) -> np.ndarray:
    return np.exp(np.minimum(a, _LOG_MAX)) - eps if domain == "log" else a


def _relative_error(mz: np.ndarray, mask: np.ndarray | None, g: np.ndarray, h: np.ndarray, domain: str, eps: float,
                    norm: float) -> float:
    rows = max(1, _CELLS_PER_BLOCK // max(1, mz.shape[1]))
    sq = 0.0
    for start in range(0, mz.shape[0], rows):  # row blocks: the N² residual never exists at once
        d = mz[start:start + rows] - _to_linear(g[start:start + rows] @ h.T, domain, eps)
        if mask is not None:
            d = np.where(mask[start:start + rows], d, 0.0)
        sq += float(np.einsum("ij,ij->", d, d))
    if norm == 0.0:
        return 0.0 if sq == 0.0 else float("inf")
    return float(np.sqrt(sq) / norm)


def _svd(a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    try:
        u, s, vt = scipy.linalg.svd(a, full_matrices=False, lapack_driver="gesdd", check_finite=False)
    except np.linalg.LinAlgError:  # gesdd's divide and conquer can fail to converge; gesvd is slower but robust
        log.warning("factorize: gesdd did not converge on a %dx%d matrix; retrying with gesvd", *a.shape)
        u, s, vt = scipy.linalg.svd(a, full_matrices=False, lapack_driver="gesvd", check_finite=False)
    u, vt = flip_signs(u, vt)
    return u, s, vt


def _randomized(a: np.ndarray, j: int, oversampling: int, power_iterations: int,
                seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Randomized subspace iteration (Halko, Martinsson & Tropp 2011, Algorithm 4.4).

    Re-orthonormalizing after every product keeps the small singular directions from being
    swamped by round-off (σ_j^(2q+1) spans many decades after q passes).
    """
    k = min(j + oversampling, min(a.shape))
    rng = np.random.default_rng(seed)
    omega = rng.standard_normal((a.shape[1], k))
    q, _ = np.linalg.qr(a @ omega)
    for _ in range(power_iterations):
        z, _ = np.linalg.qr(a.T @ q)
        q, _ = np.linalg.qr(a @ z)
    ub, s, vt = np.linalg.svd(q.T @ a, full_matrices=False)
    u, vt = flip_signs(q @ ub[:, :j], vt[:j])
    return u, s[:j], vt


def _lanczos(a: np.ndarray, j: int, solver: str, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    from scipy.sparse.linalg import ArpackNoConvergence, svds

    n = min(a.shape)
    if solver == "arpack" and j >= n:
        raise ValueError(f"factorize: lanczos (ARPACK) computes at most min(N, N') − 1 = {n - 1} terms, asked for "
                         f"{j}; use lanczos_solver='propack' or method='svd'")
    try:
        u, s, vt = svds(a, k=j, solver=solver, rng=np.random.default_rng(seed))
    except ArpackNoConvergence as e:
        raise RuntimeError(f"factorize: ARPACK did not converge for {j} terms of a {a.shape[0]}×{a.shape[1]} matrix; "
                           "try method='randomized' or 'svd'") from e
    order = np.argsort(s)[::-1]
    u, vt = flip_signs(u[:, order], vt[order])
    return u, s[order], vt


# --- iterative solvers: masked completion (ALS) and non-negative factors (HALS) -------------------------
