"""Low-rank completion of a partly measured matrix: the solvers behind
:func:`processing.factorize.factorize` when it is given a mask or ``nonnegative=True``.

- :func:`als`: regularized alternating least squares on the measured cells only, all rows
  solved at once, g and h re-balanced after every sweep (without it the fit stalls).
- :func:`hals`: hierarchical ALS for non-negative factors (with or without a mask).

Both start from a seeded spectral initialization and stop at a relative-change tolerance or
an iteration cap; they return (g, h, σ, iterations, converged).
"""

from __future__ import annotations

import numpy as np

#: What a solver returns: g (N, J), h (N', J), σ (J,), the sweeps run, whether it converged.
Solved = tuple[np.ndarray, np.ndarray, np.ndarray, int, bool]


def als(x: np.ndarray, mask: np.ndarray, u: np.ndarray, s: np.ndarray, vt: np.ndarray, lam: float, tol: float,
        max_iter: int, seed: int) -> Solved:
    """Regularized ALS on the measured cells: min Σ_Ω (x − g·h)² + λ(‖G‖² + ‖H‖²).

    Each half-sweep solves every row's J×J ridge system at once (batched), so a sweep costs
    O(N² J²) without a loop over cells. The objective cannot increase; the sweep stops when
    it falls by less than ``tol`` relative. Returns factors re-orthogonalized into the SVD
    convention (the completed matrix's own singular values).
    """
    w = mask.astype(np.float64)
    g, h = _spectral_init(u, s, vt, seed)
    lam_eye = lam * np.eye(g.shape[1])
    rows, cols = _patterns(mask), _patterns(mask.T)  # the mask is the same every sweep
    f_prev, converged, it = np.inf, False, 0
    for it in range(1, max_iter + 1):  # noqa: B007 (it: the sweeps run, reported after the loop)
        g = _ridge_rows(w, x, h, lam_eye, rows)
        h = _ridge_rows(w.T, x.T, g, lam_eye, cols)
        # Fix the gauge (g D, h D⁻¹) each sweep: the balanced SVD form has the least
        # ‖G‖² + ‖H‖² for the same product, and left alone ALS creeps towards it for
        # thousands of sweeps while the fit no longer changes.
        g, h, s = _orthogonalize(g, h)
        r = w * (x - g @ h.T)  # x is zero-filled, so r vanishes off the mask
        f = _objective(float(np.einsum("ij,ij->", r, r)), lam, g, h)
        if _stalled(f_prev, f, tol):
            converged = True
            break
        f_prev = f
    return g, h, s, it, converged


def _objective(fit: float, lam: float, g: np.ndarray, h: np.ndarray) -> float:
    """The objective of both solvers: the fit Σ_Ω (x − g·h)² plus the ridge λ(‖G‖² + ‖H‖²)."""
    return fit + lam * float(np.einsum("ij,ij->", g, g) + np.einsum("ij,ij->", h, h))


def _stalled(f_prev: float, f: float, tol: float) -> bool:
    """Whether the objective fell by less than ``tol`` (relative) in a sweep (never after the first)."""
    return bool(np.isfinite(f_prev) and f_prev - f <= tol * f_prev)


def _patterns(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """(the distinct rows of the boolean ``mask`` as 0/1 floats, each row's index into them),
    or None when fewer than half the rows repeat one. Measured masks often repeat a few
    patterns — an isotropic half-diff matrix has the same mask in every φh row (25 distinct
    of 960 rows at R = 32) — and a row's normal matrix depends on its pattern alone."""
    packed = np.packbits(mask, axis=1)
    key = np.ascontiguousarray(packed).view(np.dtype((np.void, packed.shape[1]))).ravel()
    _, first, inverse = np.unique(key, return_index=True, return_inverse=True)
    if 2 * first.size > mask.shape[0]:
        return None
    return mask[first].astype(np.float64), inverse.reshape(-1)


def _ridge_rows(w: np.ndarray, x: np.ndarray, h: np.ndarray, lam_eye: np.ndarray,
                patterns: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Row-wise ridge solutions a_i = (Σ_c w_ic h_c h_cᵀ + λI)⁻¹ Σ_c w_ic x_ic h_c, all rows at
    once; with ``patterns`` (:func:`_patterns` of w) the normal matrices once per distinct row
    of w — the O(N² J²) product of a sweep — and gathered."""
    n, j = h.shape
    hh = (h[:, :, None] * h[:, None, :]).reshape(n, j * j)
    if patterns is None:
        gram = (w @ hh).reshape(-1, j, j) + lam_eye
    else:
        distinct, index = patterns
        gram = ((distinct @ hh).reshape(-1, j, j) + lam_eye)[index]
    try:
        return np.linalg.solve(gram, (x @ h)[..., None])[..., 0]
    except np.linalg.LinAlgError:
        raise ValueError("factorize: singular normal equations in the completion (a row or column with fewer "
                         "measured cells than terms and regularization=0); raise regularization") from None


def _spectral_init(u: np.ndarray, s: np.ndarray, vt: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """g = u√σ, h = v√σ from the zero-filled matrix; dead terms (σ ≈ 0) get a small seeded
    random start, since ALS/HALS cannot move a factor pair that starts at exactly zero."""
    g, h = u * np.sqrt(s), vt.T * np.sqrt(s)
    dead = s <= s[0] * 1e-12
    if dead.any():
        rng = np.random.default_rng(seed)
        scale = 1e-3 * np.sqrt(s[0] / g.shape[0])
        g[:, dead] = scale * rng.standard_normal((g.shape[0], int(dead.sum())))
        h[:, dead] = scale * rng.standard_normal((h.shape[0], int(dead.sum())))
    return g, h


def _orthogonalize(g: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rewrite g @ h.T in the SVD convention (orthogonal u, v; g = u√σ) via two thin QRs."""
    qg, rg = np.linalg.qr(g)
    qh, rh = np.linalg.qr(h)
    us, s, vst = np.linalg.svd(rg @ rh.T)
    u, vt = flip_signs(qg @ us, vst @ qh.T)
    return u * np.sqrt(s), vt.T * np.sqrt(s), s


def hals(x: np.ndarray, mask: np.ndarray | None, u: np.ndarray, s: np.ndarray, vt: np.ndarray, lam: float, tol: float,
         max_iter: int, seed: int) -> Solved:
    """Non-negative factors by hierarchical ALS (Cichocki & Phan 2009; Gillis 2014).

    Each column of g (then h) is the exact non-negative ridge minimizer with the other
    columns fixed. Unmasked, a sweep needs only M h, Mᵀ g and two J×J Gram matrices; with a
    mask the weighted residual is kept and updated by rank-1 corrections. Initial guess:
    NNDSVD-a (Boutsidis & Gallopoulos 2008) of the spectral factors.
    """
    g, h = _nndsvd(u, s, vt, x, mask)
    w = None if mask is None else mask.astype(np.float64)
    e = None if w is None else w * (x - g @ h.T)
    x2 = float(np.einsum("ij,ij->", x, x))
    f_prev, converged, it = np.inf, False, 0
    for it in range(1, max_iter + 1):  # noqa: B007 (it: the sweeps run, reported after the loop)
        if w is None:
            _hals_dense(x.T, h, g, lam)
            xh = _hals_dense(x, g, h, lam)
            fit = x2 - 2.0 * float(np.einsum("ij,ij->", g, xh)) + float(np.einsum("ij,ij->", g.T @ g, h.T @ h))
        else:
            assert e is not None  # kept beside w
            _hals_masked(e, w, g, h, lam)
            _hals_masked(e.T, w.T, h, g, lam)  # e.T is a view: the residual is updated in place
            fit = float(np.einsum("ij,ij->", e, e))
        g, h, sigma = _balance(g, h)  # the gauge, as in _als: same product, least ridge penalty
        f = _objective(max(fit, 0.0), lam, g, h)
        if _stalled(f_prev, f, tol):
            converged = True
            break
        f_prev = f
    order = np.argsort(sigma, kind="stable")[::-1]
    return g[:, order], h[:, order], sigma[order], it, converged


def _balance(g: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rescale each pair to ‖g_j‖ = ‖h_j‖ = √σ_j with σ_j = ‖g_j‖‖h_j‖ (dead pairs to 0)."""
    a, b = np.linalg.norm(g, axis=0), np.linalg.norm(h, axis=0)
    sigma = a * b
    live = sigma > 0
    g = np.where(live, g * np.sqrt(np.divide(b, a, out=np.zeros_like(a), where=live)), 0.0)
    h = np.where(live, h * np.sqrt(np.divide(a, b, out=np.zeros_like(b), where=live)), 0.0)
    return g, h, sigma


def _hals_dense(y: np.ndarray, a: np.ndarray, b: np.ndarray, lam: float) -> np.ndarray:
    """Update the columns of ``a`` in place for y ≈ a bᵀ; return y @ b (for the objective)."""
    yb, btb = y @ b, b.T @ b
    for t in range(a.shape[1]):  # a loop over the J terms, each update a full vector operation
        num = yb[:, t] - a @ btb[:, t] + a[:, t] * btb[t, t]
        a[:, t] = np.maximum(num / max(btb[t, t] + lam, np.finfo(float).tiny), 0.0)
    return yb


def _hals_masked(e: np.ndarray, w: np.ndarray, a: np.ndarray, b: np.ndarray, lam: float) -> None:
    """Masked HALS column updates of ``a`` for y ≈ a bᵀ with residual e = w∘(y − a bᵀ) kept in step."""
    for t in range(a.shape[1]):
        bt = b[:, t]
        wb2 = w @ (bt * bt)
        new = np.maximum((e @ bt + a[:, t] * wb2) / np.maximum(wb2 + lam, np.finfo(float).tiny), 0.0)
        e -= w * np.outer(new - a[:, t], bt)
        a[:, t] = new


def _nndsvd(u: np.ndarray, s: np.ndarray, vt: np.ndarray, x: np.ndarray,
            mask: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """NNDSVD-a: per term, the dominant sign part of (u_j, v_j); zeros lifted to a small
    positive level so that HALS can still grow them."""
    v = vt.T
    parts = []
    for p in (np.maximum(u, 0), np.maximum(-u, 0), np.maximum(v, 0), np.maximum(-v, 0)):
        parts.append((p, np.linalg.norm(p, axis=0)))
    (up, nup), (un, nun), (vp, nvp), (vn, nvn) = parts
    pos = nup * nvp >= nun * nvn
    sig = np.where(pos, nup * nvp, nun * nvn)

    def unit(p: np.ndarray, n: np.ndarray) -> np.ndarray:
        return np.divide(p, n, out=np.zeros_like(p), where=n > 0)

    g = np.where(pos, unit(up, nup), unit(un, nun)) * np.sqrt(s * sig)
    h = np.where(pos, unit(vp, nvp), unit(vn, nvn)) * np.sqrt(s * sig)
    obs = x.size if mask is None else int(mask.sum())
    fill = 1e-2 * np.sqrt(max(float(x.sum()) / obs, 0.0) / g.shape[1])
    return np.where(g > 0, g, fill), np.where(h > 0, h, fill)


def flip_signs(u: np.ndarray, vt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Make Σ u_j > 0 (ties: the largest |entry| positive); v_j follows, u_j σ_j v_jᵀ unchanged."""
    s = np.sign(u.sum(axis=0))
    big = np.sign(u[np.argmax(np.abs(u), axis=0), np.arange(u.shape[1])])
    s = np.where(s == 0, big, s)
    s = np.where(s == 0, 1.0, s)
    return u * s, vt * s[:, None]
