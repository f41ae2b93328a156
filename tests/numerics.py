"""Tolerances derived from the dtype and the computation, for comparing floating results.

A comparison at a fixed ``rtol`` either hides real errors (too loose) or fails on values that
are as right as the arithmetic allows (too tight, e.g. a cancelling sum, or a BLAS kernel that
sums in another order). These helpers give elementwise bounds from first principles instead.

Float32 factors (textures written to EXR and read back): each of g, h is rounded once to
float32 (relative error ≤ eps32/2 each), and the reconstruction sums J products, so

    |M̂₃₂ − M̂| ≤ (J + 2) · eps32 · (|g| @ |h|.T)

elementwise, with a wide margin (the float64 rounding of the sum is far below it). In the log
domain the same bound holds for the exponent δ, and exp(x + δ) − ε differs from exp(x) − ε by
(M̂ + ε) · expm1(|δ|).
"""

from __future__ import annotations

import numpy as np

EPS32 = float(np.finfo(np.float32).eps)
EPS64 = float(np.finfo(np.float64).eps)


def product_sum_atol(g, h, eps: float, rows=None, cols=None) -> np.ndarray:
    """Elementwise bound on the error of ``g @ h.T`` whose factors carry a rounding of ``eps``.

    ``(J + 2) · eps · (|g| @ |h|.T)``: two roundings of the factors (≤ eps/2 each, counted
    as eps) and J products summed.
    """
    g, h = np.abs(np.asarray(g, dtype=float)), np.abs(np.asarray(h, dtype=float))
    if rows is not None:
        g = g[rows]
    if cols is not None:
        h = h[cols]
    J = g.shape[-1]
    return (J + 2) * eps * (g @ h.T)


def float32_texture_atol(factorization, rows=None, cols=None) -> np.ndarray:
    """Elementwise bound on |M̂ from float32 textures − M̂ from the float64 factorization|.

    ``factorization`` has ``g``, ``h``, ``domain`` and ``epsilon`` (a
    :class:`processing.factorize.Factorization`); ``rows``, ``cols`` select cells as in its
    ``reconstruct``.
    """
    bound = product_sum_atol(factorization.g, factorization.h, EPS32, rows, cols)
    if factorization.domain == "log":
        g = factorization.g if rows is None else factorization.g[rows]
        h = factorization.h if cols is None else factorization.h[cols]
        linear_plus_eps = np.exp(np.minimum(g @ h.T, 700.0))
        bound = linear_plus_eps * np.expm1(bound)
    return bound


def assert_within(actual, desired, atol, what: str = "") -> None:
    """Assert ``|actual − desired| ≤ atol`` elementwise (``atol`` may be an array).

    NaNs must agree in position. The message names the worst element and how far past its
    bound it is.
    """
    actual, desired = np.asarray(actual, dtype=float), np.asarray(desired, dtype=float)
    atol = np.broadcast_to(np.asarray(atol, dtype=float), np.broadcast_shapes(actual.shape, desired.shape))
    nan_a, nan_d = np.isnan(actual), np.isnan(desired)
    assert np.array_equal(nan_a, nan_d), f"{what}: NaNs differ in position"
    ok = ~nan_a
    err = np.where(ok, np.abs(actual - desired), 0.0)
    bad = err > np.where(ok, atol, np.inf)
    if bad.any():
        ratio = np.where(bad, err / np.maximum(atol, np.finfo(float).tiny), 0.0)
        i = np.unravel_index(np.argmax(ratio), ratio.shape)
        raise AssertionError(f"{what}: {int(bad.sum())} of {err.size} elements beyond their bound; worst at {i}: "
                             f"actual {actual[i]!r}, desired {desired[i]!r}, |error| {err[i]:.3g} > bound {atol[i]:.3g}")


def assert_no_failing_cases(failures, n_cases: int, what: str, key=None, show: int = 30) -> None:
    """Fail once, naming every failing case, when a test checks many cases in one go.

    ``failures`` holds one ``(case, value, bound)`` per failed check: ``case`` says which
    case and check (a tuple or a string), ``value`` what was found, ``bound`` what was
    expected. A case may fail several checks; ``key(case)`` gives the case they belong to
    (default: the whole ``case``), so the message counts cases, not checks:
    "37 of 13417 cases failed (52 checks): ..." with the first ``show`` checks listed.
    """
    if not failures:
        return
    key = key or (lambda case: case)
    n_failed = len({key(case) for case, _, _ in failures})

    def name(case):
        return ", ".join(map(str, case)) if isinstance(case, tuple) else str(case)

    lines = [f"  {name(case)}: got {value}, expected {bound}" for case, value, bound in failures[:show]]
    if len(failures) > show:
        lines.append(f"  ... and {len(failures) - show} more checks")
    raise AssertionError(f"{what}: {n_failed} of {n_cases} cases failed ({len(failures)} checks):\n" + "\n".join(lines))
