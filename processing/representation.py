"""Choosing the representation: the parametrization, domain and fit that meet the request best.

A measured BRDF can be factorized in several ways that all answer "J texture pairs": in the
slides' (ωi, ωo) parametrization or in half/difference coordinates
(:mod:`processing.parametrization`), in the linear or the log domain
(:func:`processing.factorize.factorize`'s ``log_domain``), and — where the matrix has
structurally empty cells — with those cells taken as the BRDF's zeros (the direct method,
plain SVD) or left out of the fit (the completion). :func:`choose_representation` runs every
candidate and picks:

- with a ``target_error``: the candidate that reaches it with the fewest terms (ties: the
  first in the order tried); none reaching it is an error naming the best;
- with ``terms``: the candidate with the lowest relative error at that J; errors within
  :data:`SAME_ERROR_RTOL` of the lowest are a tie, won by the first in the order tried
  (parametrizations as given, linear before log, direct before completion).

Ties never go by time or by the last digits of a convergence-limited fit: the choice
must be the same on every machine, or so must the product.

Every candidate's outcome is kept (:class:`Candidate`), so a report can show them side by
side, and the choice comes with a sentence saying why. The relative error is the one of
:mod:`processing.factorize`: ‖M − M̂‖_F / ‖M‖_F over the cells with a value, in the linear
domain — comparable across parametrizations only as far as the matrices sample the same
BRDF (each over its own cells).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

import numpy as np
import numpy.typing as npt

from .factorize import Factorization, factorize
from .matrix import BRDFMatrix, CellState

#: The measured samples a choice is judged at: unit vectors ωi, ωo (S, 3) and f_r (S,).
Samples = tuple[npt.ArrayLike, npt.ArrayLike, npt.ArrayLike]
#: The textures' errors as a renderer reads them: (Factorization, BRDFMatrix) -> (held out, against the reconstruction).
Judge = Callable[[Factorization, BRDFMatrix], tuple[float | None, float | None]]

__all__ = ["Candidate", "Choice", "choose_representation", "DOMAINS", "FITS"]

log = logging.getLogger(__name__)

DOMAINS = ("linear", "log")
#: "direct": empty cells as zeros (the method as asked; a completion where cells are
#: missing); "completion": empty cells left out of the fit (only where there are some).
FITS = ("direct", "completion")


@dataclass(frozen=True)
class Candidate:
    """One way of factorizing, and how it did.

    ``relative_error``: the factorization's, over its own matrix's cells;
    ``sample_error``: ‖f̂ − f‖/‖f‖ at the measured samples themselves (the textures as
    written, float32, looked up as a renderer reads them: :func:`sample_error`), which
    includes the binning and compares across parametrizations; NaN without samples.
    ``terms`` is None when it did not run (``note`` says why); ``method`` is the algorithm
    that ran (e.g. "svd", "als").
    """

    parametrization: str
    domain: str
    fit: str
    terms: int | None
    relative_error: float
    seconds: float
    method: str = ""
    note: str = ""
    sample_error: float = float("nan")
    #: With a judge (:func:`choose_representation`): the textures' held-out error on the
    #: validation set (:mod:`processing.product_error`; NaN: the data cannot tell), and their
    #: error against the reference reconstruction they were made from (the format's cost).
    product_error: float = float("nan")
    format_error: float = float("nan")

    @property
    def label(self) -> str:
        return f"{self.parametrization} · {self.domain} · {self.method or self.fit}"

    @property
    def ok(self) -> bool:
        return self.terms is not None and math.isfinite(self.relative_error)

    @property
    def score(self) -> float:
        """The error the choice ranks by: the held-out product error when judged, else the
        error at the samples when known, else the matrix's."""
        for e in (self.product_error, self.sample_error):
            if math.isfinite(e):
                return e
        return self.relative_error

    @property
    def target_score(self) -> float:
        """The error a target is checked against: against the reconstruction when judged
        (the format's cost, which J and R control), else :attr:`score`."""
        return self.format_error if math.isfinite(self.format_error) else self.score


@dataclass(frozen=True, eq=False)
class Choice:
    """The chosen factorization, its matrix, every candidate, and why."""

    matrix: BRDFMatrix
    factorization: Factorization
    chosen: Candidate
    candidates: tuple[Candidate, ...]
    why: str


#: Errors within this fraction of the lowest are a tie. The completion stops at a relative
#: objective drop of :data:`COMPLETION_TOL` per sweep, where its error still moves by ~1e-4
#: of itself over further sweeps (and by as much between CPUs' rounding): 1e-3 of the error
#: is beyond that, and below any difference a user would choose a representation for.
SAME_ERROR_RTOL = 1e-3

#: J search cap with a target error and no ``terms``.
MAX_SEARCH_TERMS = 32


def _terms_of(c: Candidate) -> int:
    """J of a candidate that ran (only those, ``c.ok``, are ranked by their terms)."""
    assert c.terms is not None
    return c.terms


def choose_representation(matrices: Mapping[str, BRDFMatrix], *, terms: int | None = None,
                          target_error: float | None = None, method: str = "svd",
                          domains: Sequence[str] = DOMAINS, fits: Sequence[str] = FITS, samples: Samples | None = None,
                          seed: int = 0, judge: Judge | None = None, or_best: bool = False) -> Choice:
    """Factorize every matrix (one per parametrization) in every domain and fit; choose.

    Parameters
    ----------
    matrices : mapping of parametrization name -> BRDFMatrix
        The same measurements binned in each parametrization to consider.
    terms : int, optional
        J; with ``target_error`` the cap of the search (default :data:`MAX_SEARCH_TERMS`).
    target_error : float, optional
        Choose the fewest terms that reach it.
    method : str
        The direct method ("svd", "randomized", "lanczos"; also the completion's start).
    domains, fits : sequences
        Which of :data:`DOMAINS` and :data:`FITS` to try.
    samples : (wi, wo, f_r), optional
        The measured samples (unit vectors (S, 3) and f_r (S,)): the choice then ranks by
        the error at them (:attr:`Candidate.sample_error`), which is comparable across
        parametrizations; without them by each matrix's own error.
    judge : callable (Factorization, BRDFMatrix) -> (held_out, against_reconstruction), optional
        The textures' errors as a renderer reads them (acquisition.products.judgement): the choice
        then ranks by the held-out one and a ``target_error`` is checked against the
        other (:attr:`Candidate.target_score`).
    or_best : bool
        With ``target_error``: when no candidate reaches it, choose the one closest to it
        (the ``why`` says the target was missed) instead of raising.

    Raises
    ------
    ValueError
        No candidate could run, or (with ``target_error``) none reaches it; the message
        names the best one.
    """
    if terms is None and target_error is None:
        raise ValueError("choose_representation: give terms, target_error, or both")
    if not matrices:
        raise ValueError("choose_representation: no matrix to factorize")
    for d in domains:
        if d not in DOMAINS:
            raise ValueError(f"domain must be one of {', '.join(DOMAINS)}; got {d!r}")
    for f in fits:
        if f not in FITS:
            raise ValueError(f"fit must be one of {', '.join(FITS)}; got {f!r}")
    runs: list[tuple[Candidate, Factorization | None]] = []
    for name, m in matrices.items():
        # "completion" differs from "direct" only where empty cells would otherwise be zeros:
        # with missing cells the direct fit is a completion already
        differs = bool(np.any(m.state == CellState.EMPTY)) and not np.any(m.state == CellState.MISSING)
        for domain in domains:
            for fit in fits:
                if fit == "completion" and not differs:
                    continue
                runs.append(_candidate(name, m, domain, fit, terms, target_error, method, seed, samples, judge))
    done = [(c, f) for c, f in runs if c.ok]
    candidates = tuple(c for c, _ in runs)
    what = "held-out error" if judge is not None else "error at the samples" if samples is not None else "error"
    aim = getattr(judge, "target_label", "error against the reconstruction") if judge is not None else what
    if not done:
        raise ValueError("no factorization could be computed: " + "; ".join(f"{c.label}: {c.note}" for c in candidates))
    if target_error is not None:
        reached = [(c, f) for c, f in done if c.target_score <= target_error * (1 + 1e-12)]
        if not reached and or_best:
            chosen, fac = min(done, key=lambda cf: cf[0].target_score)
            why = (f"no candidate reaches the target {target_error:.3g} ({aim}) with J <= {terms or MAX_SEARCH_TERMS}; "
                   f"the closest: {chosen.label} at J = {chosen.terms} ({chosen.target_score:.3g})")
            log.info("representation: %s", why)
            assert fac is not None  # a candidate that ran (c.ok) comes with its factorization
            return Choice(matrices[chosen.parametrization], fac, chosen, candidates, why)
        if not reached:
            best = min(done, key=lambda cf: cf[0].target_score)[0]
            raise ValueError(f"no parametrization, domain and fit reaches a relative {aim} of {target_error:g} with "
                             f"J <= {terms or MAX_SEARCH_TERMS}; the best is {best.label} at J = {best.terms}: "
                             f"{best.target_score:.3g}")
        chosen, fac = min(reached, key=lambda cf: _terms_of(cf[0]))  # min keeps the first of equals
        others = sorted((c for c, _ in reached if c is not chosen), key=_terms_of)
        why = (f"{chosen.label} reaches the target {target_error:.3g} ({aim}) with the fewest terms, J = "
               f"{chosen.terms} ({chosen.target_score:.3g})")
        if others:
            why += f"; next: {others[0].label} needs J = {others[0].terms}"
        missed = [c for c, _ in done if c.target_score > target_error * (1 + 1e-12)]
        if missed:
            why += "; not reached by " + ", ".join(c.label for c in missed)
    else:
        lowest = min(c.score for c, _ in done)
        chosen, fac = next(cf for cf in done if cf[0].score <= lowest * (1 + SAME_ERROR_RTOL))
        ranked = sorted((c for c, _ in done if c is not chosen), key=lambda c: c.score)
        why = f"{chosen.label} has the lowest {what} at J = {chosen.terms}: {chosen.score:.3g}"
        if chosen.score > lowest:
            why = (f"{chosen.label} has the lowest {what} at J = {chosen.terms} within {SAME_ERROR_RTOL:.1%} "
                   f"(tried first): {chosen.score:.4g}")
        if ranked:
            why += (f" (next: {ranked[0].label}, {ranked[0].score:.3g}; "
                    f"worst: {ranked[-1].label}, {ranked[-1].score:.3g})")
    log.info("representation: %s", why)
    assert fac is not None  # a candidate that ran (c.ok) comes with its factorization
    return Choice(matrices[chosen.parametrization], fac, chosen, candidates, why)


#: The completion's stopping rule here: a relative objective drop below 1e-5 per sweep, or
#: 3000 sweeps. Below that it creeps for hundreds of sweeps while the error moves by ~1e-4
#: of itself (measured on the demo's half-diff matrices), which no choice turns on.
COMPLETION_TOL, COMPLETION_MAX_ITER = 1e-5, 3000


def sample_error(fac: Factorization, m: BRDFMatrix, samples: Samples) -> float:
    """‖f̂ − f‖/‖f‖ at the samples (wi, wo, f), f̂ read from the factorization's textures
    exactly as they are written (:func:`processing.textures.texture_set`: float32) and as
    a renderer reads them (:class:`processing.textures.TextureBRDF`, nearest cell): the
    error of the file a user takes away, not of the float64 factors. A sample the
    textures do not cover (beyond the zenith limit) counts with f̂ = 0."""
    from .textures import TextureBRDF, texture_set

    wi, wo, f = samples
    f = np.asarray(f, dtype=np.float64)
    brdf = TextureBRDF(texture_set(fac, max_zenith_deg=m.max_zenith_deg, parametrization=m.parametrization))
    got = brdf.eval(wi, wo)
    got = np.where(np.isnan(got), 0.0, got)
    norm = float(np.linalg.norm(f))
    d = float(np.linalg.norm(got - f))
    return d / norm if norm else (0.0 if d == 0.0 else float("inf"))


def _factorize(m: BRDFMatrix, j: int | None, domain: str, fit: str, method: str, seed: int,
               target_error: float | None = None) -> Factorization:
    if fit == "direct" and target_error is None and j is not None and repeated_rows(m):
        return factorize_distinct_rows(m, j, domain, method, seed)
    return factorize(m, j, method=method, target_error=target_error, log_domain=domain == "log",
                     empty_as="zeros" if fit == "direct" else "unknown", seed=seed, tol=COMPLETION_TOL,
                     max_iter=COMPLETION_MAX_ITER)


def repeated_rows(m: BRDFMatrix) -> bool:
    """Whether ``m`` is an isotropic half-diff matrix with every cell known (none MISSING):
    its row cell (φh index r1, θh index r2), k = R·r1 + r2, then repeats the rows of r1 = 0
    for every r1 (an isotropic BRDF does not depend on φh), which
    :func:`factorize_distinct_rows` exploits. Checked (to 1e-12 relative), not assumed."""
    R = m.resolution  # the isotropic flag is not asked: a matrix read back from matrix-*.npz lacks it
    if m.parametrization != "half-diff" or m.values.shape[0] != R * R:
        return False
    if np.any(m.state == CellState.MISSING):
        return False
    v = np.where(m.state == CellState.EMPTY, 0.0, m.values).reshape(R, R, -1)
    st = m.state.reshape(R, R, -1)
    if not np.array_equal(st, np.broadcast_to(st[:1], st.shape)):
        return False
    # equal to the rounding of the rotation by φh (a model evaluated at every cell), or exactly (tiled)
    return bool(np.allclose(v, v[:1], rtol=1e-12, atol=1e-12 * float(np.abs(v).max(initial=0.0))))


def factorize_distinct_rows(m: BRDFMatrix, j: int, domain: str, method: str = "svd", seed: int = 0) -> Factorization:
    """The factorization of a matrix whose rows are R copies of R distinct rows A
    (:func:`repeated_rows`): M = E·A with E the (R², R) expansion, E^T E = R·I, so the best
    rank-J approximation of M (in either domain: the logarithm acts cell by cell) is E times
    that of A, its relative error the same, its singular values √R times A's; J <= R, the
    rank of M. An R × R² factorization instead of R² × R²: R = 64 in a fraction of a second."""
    from dataclasses import replace

    R = m.resolution
    a = np.where(m.state == CellState.EMPTY, 0.0, m.values)[:R]
    empty = (m.state == CellState.EMPTY)[:R]
    fac = factorize(a, min(int(j), R), method=method, empty=empty if empty.any() else None, empty_as="zeros",
                    log_domain=domain == "log", seed=seed)
    scale = R ** 0.25  # g h^T = E g_A h_A^T, split as √σ on both sides
    root = math.sqrt(R)
    return replace(fac, g=np.tile(fac.g, (R, 1)) / scale, h=fac.h * scale, singular_values=fac.singular_values * root,
                   spectrum=None if fac.spectrum is None else fac.spectrum * root)


def matrix_spectrum(m: BRDFMatrix) -> np.ndarray:
    """All singular values of ``m`` (missing cells as 0): from its distinct rows when they
    repeat (:func:`repeated_rows`; √R times theirs, the rest 0), else one SVD."""
    mz = np.where(m.mask, m.values, 0.0)
    if repeated_rows(m):
        R = m.resolution
        sv = np.linalg.svd(mz[:R], compute_uv=False) * math.sqrt(R)
        return np.concatenate([sv, np.zeros(min(mz.shape) - sv.size)])
    return np.linalg.svd(mz, compute_uv=False)


def _candidate(name: str, m: BRDFMatrix, domain: str, fit: str, terms: int | None, target_error: float | None,
               method: str, seed: int, samples: Samples | None,
               judge: Judge | None = None) -> tuple[Candidate, Factorization | None]:
    # A J search over a plain SVD (nothing missing, empty cells as zeros) truncates one
    # factorization at the largest J instead of factorizing again for every J tried: the
    # rank-j truncation of an SVD is the rank-j SVD.
    full: list[Factorization] = []
    reuse = (target_error is not None and method == "svd" and fit == "direct"
             and not np.any(m.state == CellState.MISSING))

    def run(j: int | None, target: float | None = None) -> tuple[Candidate, Factorization]:
        if reuse and target is None and j is not None:  # (j is None only with a target: factorize searches)
            if not full:
                full.append(_factorize(m, min(terms or MAX_SEARCH_TERMS, min(m.values.shape)), domain, fit, method,
                                       seed))
            fac = _truncated(full[0], j, m) if j < full[0].terms else full[0]
        else:
            fac = _factorize(m, j, domain, fit, method, seed, target)
        if not math.isfinite(fac.relative_error):
            raise ValueError("the reconstruction is not finite")
        err = sample_error(fac, m, samples) if samples is not None else float("nan")
        held, against = judge(fac, m) if judge is not None else (None, None)
        return Candidate(name, domain, fit, int(fac.terms), float(fac.relative_error), float(fac.seconds), fac.method,
                         "", err, float("nan") if held is None else float(held),
                         float("nan") if against is None else float(against)), fac

    try:
        if target_error is None:
            return run(terms)
        if samples is None and judge is None:  # the matrix's own error: factorize searches J itself
            return run(terms, target_error)
        return _search(run, target_error, min(terms or MAX_SEARCH_TERMS, min(m.values.shape)))
    except (ValueError, RuntimeError, np.linalg.LinAlgError) as exc:
        log.info("representation: %s %s %s: %s", name, domain, fit, exc)
        return Candidate(name, domain, fit, None, float("nan"), float("nan"), "", str(exc)), None


def _truncated(fac: Factorization, j: int, m: BRDFMatrix) -> Factorization:
    """The first ``j`` terms of an SVD factorization of ``m``, its relative error recomputed
    over the cells with a value (empty ones as the zeros a direct fit takes them for)."""
    from dataclasses import replace

    t = replace(fac, g=fac.g[:, :j], h=fac.h[:, :j], singular_values=fac.singular_values[:j], terms=j)
    target = np.where(m.state == CellState.EMPTY, 0.0, np.nan_to_num(m.values))
    norm = float(np.linalg.norm(target))
    d = float(np.linalg.norm(target - t.reconstruct()))
    return replace(t, relative_error=d / norm if norm else (0.0 if d == 0.0 else float("inf")))


def _search(run: Callable[[int], tuple[Candidate, Factorization]], target: float,
            j_max: int) -> tuple[Candidate, Factorization]:
    """The smallest J <= j_max whose error at the samples is <= target (J = 1, 2, 4, …, then
    bisection, assuming the error does not grow with J); the best tried when none is."""
    tried = {}

    def reaches(j: int) -> bool:
        tried[j] = run(j)
        return tried[j][0].target_score <= target * (1 + 1e-12)

    j, fail = 1, 0
    while not reaches(j):
        if j >= j_max:
            return min(tried.values(), key=lambda cf: cf[0].target_score)
        fail, j = j, min(2 * j, j_max)
    ok = j
    while ok - fail > 1:
        mid = (ok + fail) // 2
        ok, fail = (mid, fail) if reaches(mid) else (ok, mid)
    return tried[ok]
