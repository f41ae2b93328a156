"""The processing report of a campaign folder, and the sweeps behind its figures.

:func:`folder_report` turns ``DIR/products/`` (the matrices, ``manifest.json``,
``fits.json``) into ``report.md`` with PNG figures in ``products/figures/`` — what ``gonio
report`` and the last stage of ``gonio process`` write (the contents are listed in
:mod:`acquisition.cli.report`). :func:`method_sweep` measures the relative error against J
of every factorization method, :func:`plane_slices` f_r in the plane of incidence (measured,
reconstructed, fitted), :func:`fitted_models` rebuilds the models of ``fits.json``,
:func:`preview_section` renders the products as spheres (:mod:`processing.preview`) for the
report's "Rendered previews" section (``folder_report`` puts the lines of
``summary["preview"]`` there). These functions log; they print nothing.
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from processing.matrix import BRDFMatrix, CellState

log = logging.getLogger(__name__)

__all__ = ["folder_report", "method_sweep", "plane_slices", "fitted_models", "preview_section", "SWEEP_TERMS",
           "PREVIEW_FIGURE"]

#: J values of the sweep (those <= N are run): dense where the error falls fastest. The
#: "svd" runs share one full O(N³) SVD (:func:`_svd_sweep`); the others run once per J.
SWEEP_TERMS = (1, 2, 3, 4, 6, 8, 12, 16)

#: Points of each fitted model's line in a slice (θo from −max to +max zenith).
SLICE_POINTS = 161

COMPLETION = "als (completion)"
#: The completion sweep's starting point: a randomized SVD of the zero-filled matrix, not a
#: full one per J (the full SVD was most of a completion's time at R = 32, ~0.15 s a J). ALS
#: converges to the same fit from either: measured on a 10,157-sample adaptive folder's
#: half-diff matrix at R = 32, J = 1…16, both domains, the same sweeps and errors within
#: 1e-7 relative but one (2.6e-4, log J = 8: a stop at COMPLETION_TOL, far below the 1e-3 of
#: processing.representation.SAME_ERROR_RTOL); the sweep's two half-diff panels 7.4 -> 5 s.
COMPLETION_START = "randomized"


def method_sweep(values, mask=None, terms: Sequence[int] = SWEEP_TERMS, *, methods: Sequence[str] | None = None,
                 seed: int = 0, empty=None, log_domain: bool = False, group: str = ""):
    """Factorize at every J with every method; return (runs, notes).

    Parameters
    ----------
    values : array_like (N, N')
        f_r [1/sr]; cells outside ``mask`` may hold NaN.
    mask : array_like of bool (N, N'), optional
        True where measured (MEASURED or SYMMETRY). With unmeasured cells the direct
        methods factorize the matrix with those cells set to 0 (labelled "missing = 0")
        and the masked completion (ALS from a randomized SVD start, :data:`COMPLETION_START`)
        is swept too.
    terms : sequence of int
        The J values; those above min(N, N') are skipped (lanczos/ARPACK: above min − 1).
    methods : sequence of str, optional
        Default: all of :data:`processing.factorize.METHODS`.
    seed : int
    empty : array_like of bool (N, N'), optional
        Structurally empty cells (never scored): zeros to the direct methods, left out by
        the completion, which is then swept too.
    log_domain : bool
        Factorize log(M + ε) (labels get " log").
    group : str
        The runs' group (their panel in the figures), e.g. the parametrization.

    Returns
    -------
    runs : list of processing.report.Run
        ``relative_error`` over the measured cells (NaN with a note if the run failed).
    notes : list of str
    """
    from processing.factorize import METHODS, factorize
    from processing.report import Run
    from processing.representation import COMPLETION_MAX_ITER, COMPLETION_TOL

    methods = METHODS if methods is None else tuple(methods)
    v = np.asarray(values, dtype=np.float64)
    mk = np.ones(v.shape, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    em = np.zeros(v.shape, dtype=bool) if empty is None else np.asarray(empty, dtype=bool)
    mk = mk & ~em
    complete = bool((mk | em).all())
    suffix = " log" if log_domain else ""
    mz = np.where(mk, v, 0.0)
    norm = float(np.linalg.norm(mz))
    n = min(v.shape)
    js = sorted({int(j) for j in terms if 1 <= int(j) <= n})
    runs, notes = [], []

    def failed(label, j, exc):
        notes.append(f"{group + ' ' if group else ''}{label} at J = {j} failed: {exc}")
        log.warning("sweep: %s %s at J = %d failed: %s", group, label, j, exc)
        runs.append(Run(label, j, float("nan"), float("nan"), str(exc), group))

    for method in methods:
        label = (method if complete else f"{method} (missing = 0)") + suffix
        usable = [j for j in js if method != "lanczos" or j < n]
        if len(usable) < len(js):
            notes.append(f"{label}: J >= {n} skipped (ARPACK computes at most min(N, N') − 1 terms)")
        if method == "svd" and usable:
            try:  # one full SVD serves every J (_svd_sweep)
                svd_runs = _svd_sweep(mz, mk, norm, usable, seed, log_domain)
            except (ValueError, RuntimeError, np.linalg.LinAlgError) as exc:
                for j in usable:
                    failed(label, j, exc)
                continue
            runs += [Run(label, j, err, seconds, "", group) for j, err, seconds in svd_runs]
            continue
        for j in usable:
            try:
                fac = factorize(mz, j, method=method, seed=seed, log_domain=log_domain)
            except (ValueError, RuntimeError, np.linalg.LinAlgError) as exc:
                failed(label, j, exc)
                continue
            if mk.all():
                err = fac.relative_error
            else:  # factorize saw zeros there; the error that matters is over the measured cells
                err = _error_over(mk, mz, fac.reconstruct(), norm)
            runs.append(Run(label, j, float(err), float(fac.seconds), "", group))
    uncovered = int((~mk.any(axis=1)).sum() - em.all(axis=1).sum() + (~mk.any(axis=0)).sum() - em.all(axis=0).sum())
    if not mk.all() and uncovered and not em.any():  # rows or columns nobody measured: nothing fits them
        # (with structurally empty cells factorize gives such rows zero textures instead)
        notes.append(f"{group + ' ' if group else ''}{COMPLETION + suffix}: not swept, {uncovered} row(s)/column(s) "
                     "have no measured cell")
    elif not mk.all():
        # A rank-J completion has J(N + N' − J) unknowns; with fewer measured cells it is not posed.
        feasible = [j for j in js if j * (sum(v.shape) - j) <= int(mk.sum())]
        if len(feasible) < len(js):
            notes.append(f"{COMPLETION}: J > {max(feasible, default=0)} skipped (fewer measured cells, "
                         f"{int(mk.sum())}, than the unknowns of a rank-J matrix)")
        for j in feasible:
            try:
                fac = factorize(mz, j, method=COMPLETION_START, mask=mk | em, empty=em if em.any() else None,
                                empty_as="unknown", seed=seed, log_domain=log_domain, tol=COMPLETION_TOL,
                                max_iter=COMPLETION_MAX_ITER)
            except (ValueError, RuntimeError, np.linalg.LinAlgError) as exc:
                failed(COMPLETION + suffix, j, exc)
                continue
            runs.append(Run(COMPLETION + suffix, j, float(fac.relative_error), float(fac.seconds), "", group))
    return runs, notes


def _error_over(mk, mz, reconstructed, norm: float) -> float:
    """‖M − M̂‖_F / ‖M‖_F over the cells ``mk`` (``norm``: ‖M‖_F there); 0 for 0 / 0."""
    d = np.where(mk, mz - reconstructed, 0.0)
    return float(np.linalg.norm(d) / norm) if norm else (0.0 if not d.any() else float("inf"))


def _svd_sweep(mz, mk, norm: float, js: Sequence[int], seed: int, log_domain: bool) -> list[tuple[int, float, float]]:
    """(J, relative error over ``mk``, seconds) of the "svd" method at every J in ``js``, from
    one factorization at the largest: its first J terms are factorize's rank-J result bit
    for bit (the same decomposition of the same matrix, cut at J; signs are fixed column by
    column), so the sweep pays one O(N³) SVD instead of one per J. Each J is given that SVD's
    time, which is what a rank-J "svd" factorization costs."""
    from dataclasses import replace

    from processing.factorize import factorize

    full = factorize(mz, max(js), method="svd", seed=seed, log_domain=log_domain)
    out = []
    for j in js:
        fac = replace(full, g=full.g[:, :j], h=full.h[:, :j], singular_values=full.singular_values[:j], terms=j)
        out.append((j, _error_over(mk, mz, fac.reconstruct(), norm), float(full.seconds)))
    return out


def fitted_models(fits: Mapping[str, Mapping]):
    """Models rebuilt from ``fits.json`` entries (as :func:`acquisition.products.process._fits` fitted
    them: the fitters' default options); returns (name -> model, notes)."""
    from processing.models import CookTorrance, ModifiedPhong

    classes = {"ModifiedPhong": ModifiedPhong, "CookTorrance": CookTorrance}
    out, notes = {}, []
    for name, fit in fits.items():
        if "params" not in fit or name not in classes:
            notes.append(f"fit {name}: not drawn ({fit.get('error', 'no parameters')})")
            continue
        try:
            out[name] = classes[name](**{k: np.asarray(v, dtype=np.float64) if np.ndim(v) else float(v)
                                         for k, v in fit["params"].items()})
        except (TypeError, ValueError) as exc:
            notes.append(f"fit {name}: cannot be rebuilt from its parameters ({exc}); not drawn")
    return out, notes


def plane_slices(matrix: BRDFMatrix, reconstructed, models: Mapping | None = None, *, count: int = 3):
    """f_r in the plane of incidence at up to ``count`` θi cells (φi cell 0).

    Parameters
    ----------
    matrix : BRDFMatrix
    reconstructed : ndarray (N, N)
        M̂ of the factorization in use [1/sr].
    models : mapping of str -> BRDF, optional
        Fitted models, evaluated on a fine θo line at the slice's azimuths.
    count : int
        At most this many θi, spread over the θ cells whose slice has a value.

    Returns
    -------
    list of processing.report.Slice
        The light's side (φo cell = φi cell, θo < 0) and the forward side (φo cell
        R//2 cells on, Δφ = 180° on an even grid, θo > 0).
    """
    from processing.geometry import spherical_to_vector
    from processing.report import Slice

    R, g = matrix.resolution, matrix.grid
    theta_c = np.degrees(g.theta_centers)
    fwd = R // 2
    delta_phi = np.degrees(g.phi_centers[fwd] - g.phi_centers[0])
    # columns: the light's side (φ cell 0, so l = θ index) from grazing to the pole, then the forward side outwards
    cols = np.concatenate([np.arange(R)[::-1], R * fwd + np.arange(R)])
    x = np.concatenate([-theta_c[::-1], theta_c])
    values = np.where(matrix.mask, matrix.values, np.nan)
    candidates = [t for t in range(R) if np.isfinite(values[t, cols]).any()]
    if not candidates:
        return []
    pick = sorted({candidates[int(round(i))] for i in np.linspace(0, len(candidates) - 1, min(count, len(candidates)))})
    line = np.linspace(-float(np.degrees(g.max_zenith)), float(np.degrees(g.max_zenith)), SLICE_POINTS)
    phi_i = g.phi_centers[0]
    wo = spherical_to_vector(np.radians(np.abs(line)), np.where(line < 0, phi_i, phi_i + np.radians(delta_phi)))
    out = []
    for t in pick:
        k = t  # row of (φ cell 0, θ cell t): k = R·0 + t
        wi = spherical_to_vector(g.theta_centers[t], phi_i)
        fitted = {}
        for name, model in (models or {}).items():
            f = np.asarray(model.eval(wi, wo), dtype=np.float64)
            fitted[name] = (line, f.mean(axis=-1) if f.ndim > 1 else f)  # channels: the photocell's mean
        out.append(Slice(float(theta_c[t]), float(delta_phi), x, values[k, cols],
                         np.sqrt(np.maximum(np.where(matrix.mask[k, cols], matrix.variance[k, cols], np.nan), 0.0)),
                         matrix.state[k, cols] == CellState.SYMMETRY, np.asarray(reconstructed)[k, cols], fitted))
    return out


def load_matrix(products: Path, name: str = "matrix.npz") -> BRDFMatrix:
    path = products / name
    if not path.exists():
        raise ValueError(f"{products.parent}: no products/{name}; run `gonio process {products.parent}` first")
    with np.load(path) as d:
        missing = [k for k in ("values", "count", "variance", "state", "resolution", "max_zenith_deg") if k not in d]
        if missing:
            raise ValueError(f"{path}: lacks {', '.join(missing)}; expected a matrix written by gonio process")
        m = BRDFMatrix(int(d["resolution"]), float(d["max_zenith_deg"]), d["values"], d["count"], d["variance"],
                       d["state"], parametrization=str(d["parametrization"]) if "parametrization" in d else "standard")
    bad = m.mask & ~np.isfinite(m.values)
    if bad.any():  # only a damaged file gets here: from_samples never stores them
        log.warning("%s: %d non-finite filled cell(s) treated as missing", path, int(bad.sum()))
        m = BRDFMatrix(m.resolution, m.max_zenith_deg, m.values, m.count, m.variance,
                       np.where(bad, CellState.MISSING, m.state).astype(np.uint8), parametrization=m.parametrization)
    return m


def _load_matrices(products: Path) -> dict[str, BRDFMatrix]:
    """The standard matrix and those of the other parametrizations gonio process wrote."""
    out = {"standard": load_matrix(products)}
    for path in sorted(products.glob("matrix-*.npz")):
        m = load_matrix(products, path.name)
        out[m.parametrization] = m
    return out


def _at_cells_of(fac, parametrization: str, target: BRDFMatrix) -> np.ndarray:
    """The factorization (of a matrix in ``parametrization``) evaluated at the cell-pair
    centres of ``target``'s (standard) grid, nearest cell, as a renderer would from the
    texture files."""
    from processing.parametrization import get_parametrization
    from processing.textures import TextureBRDF, TextureSet

    if parametrization == target.parametrization:
        return fac.reconstruct()
    wi, wo, _ = get_parametrization(target.parametrization).centres(target.resolution, target.max_zenith_deg)
    ts = TextureSet(fac.g, fac.h, np.ravel(fac.singular_values), target.resolution, target.max_zenith_deg, fac.method,
                    "", "", 0, 1, fac.domain, fac.epsilon, fac.relative_error, parametrization=parametrization)
    return np.nan_to_num(TextureBRDF(ts, "nearest").eval(wi, wo), nan=0.0)


#: Gauss–Newton steps of the homomorphic factorization's refinement in the report (its log
#: fit weighs the diffuse floor like the peak; a few linear-domain steps fix that).
HOMOMORPHIC_REFINE = 10


#: The homomorphic comparison runs unasked only on standard matrices of at most this many
#: cells (R <= 16): its sparse least squares grow with the cells — both runs take ~0.5 s at
#: R = 16, ~3 s at R = 24, ~15 s at R = 32 (measured, one BLAS thread), where the rest of the
#: report takes a few seconds. Larger ones: on request (``folder_report(homomorphic=True)``,
#: ``gonio report DIR --homomorphic``).
HOMOMORPHIC_MAX_CELLS = 2**16
#: The method sweep (every method × domain) runs on matrices of at most this many cells
#: (R <= 38): beyond, its completions take minutes and no choice depends on them.
SWEEP_MAX_CELLS = 2**21


def _homomorphic_wanted(m: BRDFMatrix, requested: bool | None) -> bool:
    """Run the comparison: as ``requested``, or (None) when the matrix is small enough to be cheap."""
    return requested if requested is not None else m.values.size <= HOMOMORPHIC_MAX_CELLS


def _homomorphic_skipped(m: BRDFMatrix, requested: bool | None) -> str:
    """The report's line for a homomorphic comparison that did not run, and how to ask for it."""
    n = m.values.shape[0]
    why = "not asked for" if requested is False else (f"not run on the {n}×{n} standard matrix ({m.values.size:,} "
                                                      f"cells, more than {HOMOMORPHIC_MAX_CELLS:,}: its fit grows "
                                                      "with the cells)")
    return (f"homomorphic p·q·p (McCool et al. 2001): {why}; `gonio report DIR --homomorphic` (with the same "
            "--out, if any) adds it")


def _homomorphic_runs(m: BRDFMatrix):
    """The homomorphic factorization p(ωi)·q(ωh)·p(ωo) of the standard matrix, as McCool et
    al. fit it (log domain) and refined in the linear domain: one "term" each, for the
    comparison (runs in the standard panel, notes)."""
    from processing.homomorphic import homomorphic_factorize
    from processing.report import Run

    runs, notes = [], []
    log.info("report: homomorphic factorization of the %d×%d standard matrix (two fits)", *m.values.shape)
    for label, refine in (("homomorphic p·q·p", 0), ("homomorphic p·q·p refined", HOMOMORPHIC_REFINE)):
        t0 = time.perf_counter()
        try:
            h = homomorphic_factorize(m, refine=refine)
        except (ValueError, RuntimeError, np.linalg.LinAlgError) as exc:
            notes.append(f"{label}: {exc}")
            continue
        runs.append(Run(label, 1, float(h.relative_error), time.perf_counter() - t0, "", "standard"))
    return runs, notes


#: The texture images' axes per parametrization: (title, θ label, θ extent [deg] or None for
#: the grid's zenith limit) of the row (g) and column (h) textures.
_TEXTURE_AXES = {"half-diff": {"g": ("half vector ωh", "√θh cells (θh = 90°·(x/90)²)", 90.0),
                               "h": ("difference ωd", "θd [deg]", 90.0)}}


def _summary(products: Path) -> dict:
    manifest = products / "manifest.json"
    if manifest.exists():
        return json.loads(manifest.read_text())["summary"]
    log.warning("%s: no manifest.json; reporting with J = 4 (svd) and the fits in fits.json", products)
    fits = products / "fits.json"
    return {"factorization": {"method": "svd", "terms": 4},
            "fits": json.loads(fits.read_text()) if fits.exists() else {}}


def folder_report(folder: str | Path, summary: Mapping | None = None, *, products: str | Path | None = None,
                  homomorphic: bool | None = None) -> list[str]:
    """Write ``products/report.md`` and its figures for a processed campaign folder.

    Parameters
    ----------
    folder : path-like
        A campaign folder with ``products/matrix.npz`` (``gonio process`` writes it).
    summary : mapping, optional
        The summary of :func:`acquisition.products.process.process_folder`; default: the one in
        ``products/manifest.json``. Its ``"preview"``, Markdown lines from
        :func:`preview_section`, if any, go after the facts (and the figure into the files).
    products : path-like, optional
        Where the report goes (default ``DIR/products``; a read-only folder needs another,
        :func:`acquisition.products.staging.products_folder`). The products it reports on are read
        from there, or from ``DIR/products`` when it holds none (``gonio process --out``
        wrote them there, or the folder's own are reported elsewhere).
    homomorphic : bool, optional
        Run the homomorphic comparison (True), or not (False); default: when the standard
        matrix has at most :data:`HOMOMORPHIC_MAX_CELLS` cells. The report says when it
        did not run, and how to ask for it.

    Returns
    -------
    list of str
        The files written, relative to ``products``.
    """
    from acquisition.products.staging import products_folder
    from processing.factorize import METHODS, factorize
    from processing.report import fmt, write_processing_report
    from processing.representation import (
        COMPLETION_MAX_ITER,
        COMPLETION_TOL,
        DOMAINS,
        factorize_distinct_rows,
        matrix_spectrum,
        repeated_rows,
    )

    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"{folder}: no such campaign folder")
    out = products_folder(folder, products)
    source = out if products is None or (out / "matrix.npz").exists() else folder / "products"
    matrices = _load_matrices(source)
    m = matrices["standard"]
    summary = dict(summary) if summary is not None else _summary(source)
    products = out
    products.mkdir(parents=True, exist_ok=True)
    notes = []
    f = summary.get("factorization", {})
    terms = int(f.get("terms", 4))
    method = f.get("method") if f.get("method") in METHODS else "svd"  # "als"/"hals" ran from an svd start
    p = f.get("parametrization", "standard")
    if p not in matrices:
        notes.append(f"the {p} matrix is not in products/: the report refactorizes the standard one")
        p = "standard"
    domain, fit = f.get("domain", "linear"), f.get("fit", "direct")
    chosen = matrices[p]
    if fit == "direct" and repeated_rows(chosen):  # an isotropic half-diff matrix: from its R distinct rows
        fac = factorize_distinct_rows(chosen, min(terms, chosen.resolution), domain, method)
    else:
        fac = factorize(chosen, min(terms, chosen.values.shape[0]), method=method, log_domain=domain == "log",
                        empty_as="unknown" if fit == "completion" else "zeros", tol=COMPLETION_TOL,
                        max_iter=COMPLETION_MAX_ITER)
    complete = bool(chosen.mask.all())
    spectrum = matrix_spectrum(chosen)
    runs, sweep_notes = [], []
    for name, mx in matrices.items():  # every parametrization × method × domain, side by side
        if mx.values.size > SWEEP_MAX_CELLS:
            sweep_notes.append(f"method sweep of the {name} matrix ({mx.values.shape[0]:,}×{mx.values.shape[1]:,}) "
                               f"skipped: more than {SWEEP_MAX_CELLS:,} cells (its completion runs alone would take "
                               "minutes); the factorization in use and its candidates are above")
            log.info("report: %s", sweep_notes[-1])
            continue
        for d in DOMAINS:
            t0 = time.perf_counter()
            r, n = method_sweep(mx.values, mx.mask, empty=mx.empty if mx.empty.any() else None, log_domain=d == "log",
                                group=name)
            log.info("report: method sweep of the %s matrix (%d×%d, %s): %d runs in %.1f s", name, *mx.values.shape, d,
                     len(r), time.perf_counter() - t0)
            runs += r
            sweep_notes += n
    skipped = None
    if _homomorphic_wanted(m, homomorphic):
        homomorphic_runs, homo_notes = _homomorphic_runs(m)
    else:
        homomorphic_runs, homo_notes, skipped = [], [], _homomorphic_skipped(m, homomorphic)
        log.info("report: %s", skipped)
    runs += homomorphic_runs
    models, fit_notes = fitted_models(summary.get("fits", {}))
    slices = plane_slices(m, _at_cells_of(fac, p, m), models)
    states = ", ".join(f"{st.name.lower()} {m.fraction(st):.1%}" for st in CellState if m.fraction(st))
    label = f"{p}, {domain}, {fac.method}"
    from acquisition.products.judgement import product_facts

    facts = [*product_facts(summary),
             f"samples: {summary.get('samples', 'n/a')} on an R = {m.resolution} grid (N = {m.resolution ** 2} cells, "
             f"θ up to {m.max_zenith_deg:g}°)",
             f"cells (standard): {states}",
             *_reconstruction_facts(summary.get("reconstruction", {})),
             f"factorization in use: {label}, J = {fac.terms}, relative error {fmt(fac.relative_error, '.3%')} "
             f"({fmt(fac.seconds, '.3g')} s)"]
    if f.get("why"):
        facts.append(f"why: {f['why']}")
    cands = [c for c in f.get("candidates", []) if c.get("relative_error") is not None]
    if cands:
        facts.append("candidates (J, relative error): " + "; ".join(
            f"{c['parametrization']} · {c['domain']} · {c['method']} J = {c['terms']} {fmt(c['relative_error'], '.3%')}"
            for c in sorted(cands, key=lambda c: c["relative_error"])))
    if skipped:
        facts.append(skipped)
    for r in homomorphic_runs:
        facts.append(f"{r.method} (McCool et al. 2001; positive factors a renderer can store in 8 bits): "
                     f"relative error {fmt(r.relative_error, '.3%')} on the standard cells ({fmt(r.seconds, '.3g')} s)")
    facts.append("singular values [1/sr]: " + ", ".join(fmt(v, ".4g") for v in np.ravel(fac.singular_values)))
    title = f"{summary.get('campaign') or folder.name}: processing report"
    preview = list(summary.get("preview", ()))  # preview_section's lines, when the caller rendered the products
    written = write_processing_report(
        products, title=title, facts=facts, spectrum=spectrum, runs=runs, slices=slices,
        textures={"g": fac.g, "h": fac.h, "sigma": fac.singular_values, "resolution": chosen.resolution,
                  "max_zenith_deg": chosen.max_zenith_deg, "axes_of": _TEXTURE_AXES.get(p),
                  "axes_note": "; half-diff: rows ωh in cells uniform in √θh, columns ωd" if p == "half-diff" else "",
                  "label": f"The J = {fac.terms} texture pairs of the factorization in use ({label})."},
        fits=summary.get("fits", {}), chosen_terms=fac.terms,
        spectrum_label=(f"{p}, " if p != "standard" else "") + ("" if complete else "missing cells as 0"),
        reconstructed_label=f"reconstructed, J = {fac.terms} ({label})",
        extra_notes=notes + sweep_notes + homo_notes + fit_notes, sections=preview)
    return written + ([PREVIEW_FIGURE] if preview and (products / PREVIEW_FIGURE).exists() else [])


def _reconstruction_facts(r: dict) -> list[str]:
    """The report's line on how the matrix came from the samples (none for plain binning)."""
    from processing.report import fmt

    if r.get("method") != "scattered":
        return []
    return [f"matrix from the scattered samples: the BRDF reconstructed by local regression in warped half/difference "
            f"coordinates ({r.get('neighbours')} neighbours, prior {r.get('prior')}) and evaluated at the cell "
            f"centres; leave-one-out error estimate {fmt(r.get('error_estimate'), '.3%')}"]


#: The rendered previews, relative to products/ (as the report links it).
PREVIEW_FIGURE = "figures/preview.png"
#: The column of the export as Mitsuba 3 renders it.
MITSUBA_COLUMN = "brdf.bsdf (Mitsuba 3)"


def _mitsuba_column(export: Path, size: int, notes: list[str]) -> dict:
    """{MITSUBA_COLUMN: images} of :func:`processing.preview_mitsuba.preview_images_mitsuba`,
    or {} and a note: the column is optional, so a missing or failing Mitsuba is said, not raised."""
    from processing.preview_mitsuba import POINT_SPP, SKY_SPP, VARIANT, mitsuba_version, preview_images_mitsuba

    started = time.perf_counter()
    try:
        images = preview_images_mitsuba(export, size=size)
    except RuntimeError as exc:  # Mitsuba's own errors (the file it refused, a plugin); ours are ValueError
        log.warning("previews: Mitsuba 3 could not render %s: %s", export, exc)
        notes.append(f"{export.name} not rendered in Mitsuba 3: {str(exc).splitlines()[0] if str(exc) else exc!r}")
        return {}
    if images is None:
        notes.append(f"{export.name} not rendered in Mitsuba 3: it is not installed (pip install mitsuba) or has no "
                     f"{VARIANT} variant")
        return {}
    log.info("previews: %s rendered by Mitsuba %s in %.1f s", export.name, mitsuba_version(),
             time.perf_counter() - started)
    notes.append(f"renderers: every column but the last is gonio's own (processing.preview: rays through the pixel "
                 f"centres, the lights in closed form, the sky by quadrature, each product as its reader evaluates it "
                 f"with the light as ωi); \"{MITSUBA_COLUMN}\" is Mitsuba {mitsuba_version()} ({VARIANT}, its "
                 f"'measured' plugin reading {export.name}, direct illumination, {POINT_SPP} samples a pixel under the "
                 f"point light and the sun, {SKY_SPP} under the sky) — the file as a renderer reads it, with the view "
                 "as ωi. Its error images also hold its sampling noise, and under the environment the truth's "
                 "quadrature noise at the limb, which our columns share with the truth (the same directions) and "
                 "Mitsuba's does not")
    return {MITSUBA_COLUMN: images}


def preview_section(products: str | Path, brdfs: Mapping, truth=None, mitsuba_export: Path | None = None) -> list[str]:
    """Render ``brdfs`` as spheres into ``products/figures/preview.png``; return the Markdown
    lines of the report's "Rendered previews" section.

    Parameters
    ----------
    products : path-like
        The products folder the report is written into (``report.md`` links the figure
        relative to it).
    brdfs : mapping of str -> object with ``eval(wi, wo)``
        The products to show, by the name of the file they came from, e.g.
        ``{"reconstruction": ScatteredBRDF, "textures.exr": TextureBRDF.from_files(...),
        "brdf.binary": read_merl(...)}`` (:mod:`processing.preview`: anything with eval).
    truth : BRDF, optional
        The analytic sample when it is known (a simulated run): its column, each product's
        relative-error images and a table of the images' relative L2 errors.
    mitsuba_export : path, optional
        An RGL ``brdf.bsdf``: when Mitsuba 3 is installed, a last column of it as Mitsuba
        renders it (:mod:`processing.preview_mitsuba`) and a note saying which renderer made
        which column; without Mitsuba a note instead.

    Returns
    -------
    list of str
        Markdown lines (for ``summary["preview"]``, which :func:`folder_report` places after
        the report's facts); a note instead of the figure when matplotlib is missing or
        there is nothing to render.
    """
    import importlib.util

    from processing.preview import POINT_LIGHT_DIRECTION, STUDIO, preview_figure, preview_settings
    from processing.report import markdown_table, notes_md

    lines = ["## Rendered previews", ""]
    if not brdfs:
        return lines + ["> note: no product to render", ""]
    if importlib.util.find_spec("matplotlib") is None:
        log.warning("matplotlib is not installed (pip install 'gonio[report]'): no rendered previews")
        return lines + ["> note: figure not drawn: matplotlib is not installed (pip install 'gonio[report]')", ""]
    size, directions, settings = preview_settings(list(brdfs.values()) + ([truth] if truth is not None else []))
    notes: list[str] = []
    rendered = {} if mitsuba_export is None else _mitsuba_column(Path(mitsuba_export), size, notes)
    errors = preview_figure(Path(products) / PREVIEW_FIGURE, brdfs, truth, notes=notes, rendered=rendered)
    point_deg = float(np.degrees(np.arccos(POINT_LIGHT_DIRECTION[2])))
    sun_deg = float(np.degrees(np.arccos(STUDIO.sun_direction[2])))
    lines += [f"A unit sphere of each product seen by an orthographic camera ({settings}; tangents along the circles "
              f"of latitude about the vertical). Top: a distant point light {point_deg:.0f}° from the view "
              f"(upper left). Below: a studio environment — a gradient from {STUDIO.nadir:g} (down) to "
              f"{STUDIO.zenith:g} (up) W/(m² sr) integrated with {directions} cosine-distributed directions per pixel "
              f"(exact for a diffuse surface; a glossy lobe shows the quadrature as pixel noise), and a sun "
              f"{sun_deg:.0f}° from the view (upper right). One exposure per row ("
              + ("the truth's" if truth is not None else "the first image's") + " 99th percentile is white), sRGB."
              + (" Under each product: its relative error |f − t| / max(t, 1 % of the truth's 99th percentile)." if
                 truth is not None else ""), "",
              f"![rendered previews]({PREVIEW_FIGURE})", ""]
    if errors:
        table, table_notes = markdown_table(["product", "point light", "environment"],
                                            [(name, e["point"], e["environment"]) for name, e in errors.items()],
                                            ["", ".2%", ".2%"])
        lines += ["Relative L2 error of each image against the truth's, over the sphere:", "", table, ""]
        notes += table_notes
    log.info("previews: %s, %d product(s), %d x %d px, %d directions", PREVIEW_FIGURE, len(brdfs), size, size,
             directions)
    return lines + notes_md(notes)


def previews(products, files: list[str], reference, models: dict, truth, from_reconstruction: bool) -> list[str]:
    """The report's rendered previews (acquisition.products.report.preview_section): the
    reconstruction and each product as its reader reads the file, beside the truth when
    the run was simulated."""
    from processing.merl import read_merl
    from processing.rgl_bsdf import RGLBSDF

    brdfs: dict[str, Any] = {"reconstruction" if from_reconstruction else "reference reconstruction": reference}
    if "textures.exr" in files:
        from processing.textures import TextureBRDF

        brdfs["textures.exr"] = TextureBRDF.from_files(products / "textures.exr", "bilinear")
    if "brdf.binary" in files:
        brdfs["brdf.binary"] = read_merl(products / "brdf.binary", invalid="zero")
    if "brdf.bsdf" in files:
        brdfs["brdf.bsdf"] = RGLBSDF.from_file(products / "brdf.bsdf")
    if "CookTorrance" in models:
        brdfs["fits.json CookTorrance"] = models["CookTorrance"]
    # and the export as Mitsuba 3 renders it, when Mitsuba is installed
    return preview_section(products, brdfs, truth,
                           mitsuba_export=products / "brdf.bsdf" if "brdf.bsdf" in files else None)
