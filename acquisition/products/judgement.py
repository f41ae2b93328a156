"""The products of ``gonio process`` judged as their readers see them, and the textures
chosen by that judgement.

Every product a user takes away — the matrix, the textures, the MERL table, the fitted
models, the renderer export — is a BRDF read by its own lookup at any pair of directions.
Its stated error is the held-out estimate of :mod:`processing.product_error` on the
validation set (uniform in solid angle, cos²θi-weighted), made against the campaign's
**reference reconstruction** (the scattered reconstruction the products come from, or — for
a binned campaign — one built from the same samples for the judgement alone), with the
samples held out by whole groups (:func:`sample_groups`): a fly scan's paths, otherwise
five folds of the configurations. Beside it: the format's floor (the truth tabulated in the
format when the run was simulated; the reconstruction re-tabulated otherwise) and, in
simulation, the true error.

Textures from a reconstruction are made at the resolution and with the terms that bring
their error against the reconstruction to at most :data:`TARGET_FRACTION` of the
measurement's own held-out error (or ``--target-error``), trying the resolutions of
:data:`RESOLUTION_LADDER` in turn (:func:`choose_textures`); where none reaches it, the best
one found is written and the summary says the target was missed.
"""

from __future__ import annotations

import logging
import tomllib
from dataclasses import dataclass

import numpy as np

from processing.product_error import ProductJudge
from processing.representation import Choice

log = logging.getLogger(__name__)

#: The texture resolutions: the coarsest that reaches the target is written, the finest when
#: none does (tried finest first: one resolution when the target is out of reach). An isotropic
#: half-diff matrix is factorized from its R distinct rows (processing.representation), so
#: R = 64 costs ~R³ evaluations of the reconstruction and an R × R² SVD; the standard
#: parametrization (an R² × R² SVD) — and every one of an anisotropic reconstruction, whose rows
#: do not repeat — only up to :data:`STANDARD_MAX_RESOLUTION`.
RESOLUTION_LADDER = (16, 24, 32, 48, 64)
STANDARD_MAX_RESOLUTION = 24
#: The textures' target against the reconstruction, as a fraction of the measurement's own
#: held-out error: the product then adds at most ~12 % to it (in quadrature).
TARGET_FRACTION = 0.5
#: MERL's own layout (θh, θd, φd): the table a reconstruction is tabulated at by default.
MERL_NATIVE = (90, 90, 180)
#: Most terms the search tries at one resolution.
MAX_TERMS = 64


#: k of the k-fold over configurations: each sample is predicted from the 80 % of the
#: configurations outside its fold.
FOLDS = 5


def sample_groups(s, ok, paths: np.ndarray | None) -> np.ndarray:
    """The fold of each valid sample, held out together: a fly scan's paths each whole (the
    readings along a sweep predict each other too well), otherwise :data:`FOLDS` folds of
    the configurations, dealt at random (seeded: the same every run).

    Not an adaptive campaign's stages: a stage holds up to a third of the samples, in the
    regions the previous ones chose, so predicting it from the others is predicting from
    another design — measured on the demo rig, whole stages held out stated the
    reconstruction's error 1.4× (914 samples) and 2.6× (10,157 samples) its true one, five
    folds of configurations 1.05× and 1.28×."""
    n = int(np.sum(ok))
    if paths is not None:  # the scan's (acquisition.methods.ScanMode.groups): a fly scan's paths
        return paths[ok]
    return np.random.default_rng(FOLDS).permutation(n) % FOLDS


def simulated_truth(meta: dict):
    """The BRDF the simulator was given (the rig's ``[sample]``) when the journal holds a
    simulated run; else None (a real sample's truth is unknown)."""
    if meta.get("simulated") != "True" or not meta.get("rig_text"):
        return None
    from simulator.sample import sample_from_table

    table = tomllib.loads(meta["rig_text"]).get("sample")
    return sample_from_table(table, "rig.toml").model


def reference_reconstruction(s, ok, rec, max_zenith_deg: float):
    """The reconstruction the products are judged against: ``rec`` (the products' own), else
    a scattered reconstruction of the same samples (a fitted Cook–Torrance prior)."""
    if rec is not None:
        return rec
    from processing.scattered import ScatteredBRDF

    return ScatteredBRDF.from_samples(s.phi_i[ok], s.theta_i[ok], s.phi_o[ok], s.theta_o[ok], s.brdf.f_r[ok],
                                      isotropic=s.isotropic, reciprocal=s.reciprocal, prior="fit",
                                      max_zenith_deg=max_zenith_deg)


def make_judge(s, ok, reference, groups, max_zenith_deg: float, truth=None) -> ProductJudge:
    """The judge of this campaign's products (:class:`processing.product_error.ProductJudge`)."""
    held = reference.held_out_residuals(groups)
    log.info("held out by %d groups: %d of %d samples predicted", len(np.unique(groups)), int(np.isfinite(held).sum()),
             held.size)
    sigma = np.asarray(s.brdf.sigma, dtype=np.float64)[ok]
    ti, to = float(np.max(s.theta_i[ok])), float(np.max(s.theta_o[ok]))
    sampled = (max(ti, to),) * 2 if s.reciprocal else (ti, to)  # reciprocity swaps them
    return ProductJudge(reference, held, sigma, max_zenith_deg=max_zenith_deg, truth=truth, sampled_zenith_deg=sampled)


# -- each product at the validation pairs ----------------------------------------------------------
def texture_values(fac, parametrization: str, max_zenith_deg: float, judge: ProductJudge) -> np.ndarray:
    """The textures as written (float32) and read bilinearly, at the validation pairs."""
    from processing.textures import TextureBRDF, texture_set

    tb = TextureBRDF(texture_set(fac, max_zenith_deg=max_zenith_deg, parametrization=parametrization), "bilinear")
    return judge.at(tb)


def matrix_values(m, judge: ProductJudge) -> np.ndarray:
    """The matrix read bilinearly between its cell centres (missing cells dropped)."""
    from acquisition.study.tradeoff_metrics import matrix_lookup

    return matrix_lookup(m, judge.wi, judge.wo)


def merl_values_of(model, judge: ProductJudge) -> np.ndarray:
    """``model`` tabulated in MERL's layout and read by MERL's nearest bin, at the pairs: the
    value of the bin's centre (what the file holds there)."""
    from processing.merl import bin_centre_directions, merl_index

    cwi, cwo = bin_centre_directions()
    idx = merl_index(judge.wi, judge.wo)
    return judge.at(_At(model, cwi.reshape(-1, 3)[idx], cwo.reshape(-1, 3)[idx]))


@dataclass(frozen=True)
class _At:
    """A BRDF read at fixed pairs in place of the ones asked (a table's bin centres)."""

    model: object
    wi: np.ndarray
    wo: np.ndarray

    def eval(self, wi, wo):
        return self.model.eval(self.wi, self.wo)


def truth_matrix(truth, R: int, parametrization: str, max_zenith_deg: float, isotropic: bool = False):
    """The truth at a matrix's cell centres, as a fully measured :class:`BRDFMatrix` (the
    channel mean of a coloured truth: a photocell has one band); ``isotropic``: the truth
    is (the campaign declares it), so a half-diff matrix's rows repeat over φh."""
    from processing.matrix import BRDFMatrix, CellState, brdf_matrix
    from processing.parametrization import get_parametrization

    p = get_parametrization(parametrization)
    if isotropic and parametrization == "half-diff":  # rows repeat over φh: R³ evaluations, tiled
        wi, wo, valid = p.centres(R, max_zenith_deg, rows=R)
        f = np.asarray(truth.eval(wi, wo), dtype=np.float64)
        f = np.where(valid, f.mean(axis=-1) if f.ndim == 3 else f, 0.0)
        values, valid = np.tile(f, (R, 1)), np.tile(valid, (R, 1))
    else:
        values = brdf_matrix(truth, R, max_zenith_deg=max_zenith_deg, parametrization=parametrization)
        values = values.mean(axis=0) if values.ndim == 3 else values
        valid = p.valid(R, max_zenith_deg)
    state = np.where(valid, CellState.MEASURED, CellState.EMPTY).astype(np.uint8)
    return BRDFMatrix(R, max_zenith_deg, values, valid.astype(np.int64), np.full(values.shape, np.nan), state,
                      False, False, parametrization)


def texture_floor(truth, R: int, parametrization: str, domain: str, terms: int, max_zenith_deg: float,
                  judge: ProductJudge, isotropic: bool = False) -> np.ndarray:
    """The truth tabulated as these textures are (same grid, J and domain), at the pairs."""
    from processing.factorize import factorize
    from processing.representation import factorize_distinct_rows, repeated_rows

    m = truth_matrix(truth, R, parametrization, max_zenith_deg, isotropic)
    fac = (factorize_distinct_rows(m, terms, domain) if repeated_rows(m)
           else factorize(m, terms, log_domain=domain == "log"))
    return texture_values(fac, parametrization, max_zenith_deg, judge)


# -- each product judged ------------------------------------------------------------------------
def texture_score(judge, max_zenith: float, binned: bool = False):
    """The representation choice's judge: a candidate's textures, as written and read
    bilinearly, held out, and against the reference reconstruction (acquisition.products.judgement) —
    or, for a binned matrix, the factorization's own error against that matrix."""
    def score(fac, m):
        e = judge.judge("textures", texture_values(fac, m.parametrization, max_zenith, judge))
        return e.held_out, (fac.relative_error if binned else e.against_reconstruction)

    score.target_label = ("the factorization's error against its matrix" if binned  # type: ignore[attr-defined]
                          else "error against the reconstruction")
    return score


def judge_matrix(name: str, m, judge: ProductJudge, truth):
    """A matrix product (its file ``name``) read bilinearly between its cell centres; floor: the
    truth at those centres."""
    floor = None
    if truth is not None:
        floor = matrix_values(truth_matrix(truth, m.resolution, m.parametrization, m.max_zenith_deg, m.isotropic),
                              judge)
    return judge.judge(name, matrix_values(m, judge), floor_values=floor)


def judge_textures(fac, m, chosen, judge: ProductJudge, truth):
    """textures.exr as written, read bilinearly; floor: the truth tabulated and factorized alike."""
    floor = None
    if truth is not None:
        floor = texture_floor(truth, m.resolution, m.parametrization, chosen.domain, int(fac.terms), m.max_zenith_deg,
                              judge, m.isotropic)
    return judge.judge("textures.exr", texture_values(fac, m.parametrization, m.max_zenith_deg, judge),
                       floor_values=floor)


def judge_merl(path, judge: ProductJudge, truth):
    """brdf.binary as written, read by MERL's nearest bin; floor: the truth at the bin centres."""
    from processing.merl import read_merl

    floor = merl_values_of(truth, judge) if truth is not None else None
    return judge.judge("brdf.binary", judge.at(read_merl(path, invalid="zero")), floor_values=floor)


# -- the textures' choice --------------------------------------------------------------------------
@dataclass(frozen=True)
class TextureChoice:
    """The chosen factorization (processing.representation.Choice), its matrices (one per
    parametrization tried at the chosen resolution), the resolution, the target and whether
    it was reached, and a sentence on the resolutions tried."""

    choice: Choice
    matrices: dict
    resolution: int
    target: float | None
    reached: bool
    tried: str


def choose_textures(rec, judge: ProductJudge, *, terms: int | None, target: float | None, resolution: int | None,
                    parametrizations, domains, method: str, max_zenith_deg: float) -> TextureChoice:
    """The textures from reconstruction ``rec``: with ``terms`` that J, else the fewest terms
    whose error against the reconstruction is <= ``target``; at ``resolution``, else the
    coarsest of :data:`RESOLUTION_LADDER` where the target is reached, the finest when none
    does (module notes). Candidates are ranked by their held-out error."""
    from processing.representation import choose_representation

    score = texture_score(judge, max_zenith_deg)
    ladder: tuple[int, ...] = (resolution,) if resolution else RESOLUTION_LADDER
    if not rec.isotropic and not resolution:  # no repeated rows: R⁴ evaluations and an R² × R² SVD each
        ladder = tuple(R for R in ladder if R <= STANDARD_MAX_RESOLUTION)
    # Finest first: a finer grid is no worse (its error against the reconstruction falls with
    # R), so when the finest misses the target it is the one written, at the cost of one
    # resolution; when it reaches it, coarser ones are tried while they still do.
    best = None
    notes = []
    for R in sorted(ladder, reverse=True):
        names = [p for p in parametrizations if p != "standard" or R <= STANDARD_MAX_RESOLUTION or resolution]
        matrices = {p: filled_from_prior(rec, rec.to_matrix(R, parametrization=p, max_zenith_deg=max_zenith_deg))
                    for p in names}
        if not _reaches_somewhere(matrices):
            break
        j_max = min(terms or MAX_TERMS, R * R)
        choice = choose_representation(matrices, terms=terms or j_max, target_error=None if terms else target,
                                       method=method, domains=domains, fits=("direct",), judge=score, or_best=True)
        c = choice.chosen
        notes.append(f"R = {R}: {c.label} J = {c.terms}, {c.format_error:.2%} against the reconstruction")
        reached = target is not None and c.format_error <= target * (1 + 1e-12)
        if best is None or reached:
            best = (choice, matrices, R, reached)
        if not reached:
            break
    if best is None:
        raise ValueError("no texture resolution could be factorized (the reconstruction covers no cell)")
    choice, matrices, R, reached = best
    return TextureChoice(choice, matrices, R, target, reached, "; ".join(notes))


def filled_from_prior(rec, m):
    """``m`` with the cells the reconstruction does not cover (MISSING: no sample near) set to
    its fitted prior's value there (0 without a prior), and counted as measured with no
    sample (count 0): a renderer reads every cell of a file, and a completion of the
    missing cells would cost a minute where the prior is the data's own best guess."""
    from processing.matrix import BRDFMatrix, CellState
    from processing.parametrization import get_parametrization

    missing = m.state == CellState.MISSING
    if not missing.any():
        return m
    values = m.values.copy()
    if rec.prior is not None:
        wi, wo, _ = get_parametrization(m.parametrization).centres(m.resolution, m.max_zenith_deg)
        p = np.asarray(rec.prior.eval(wi[missing], wo[missing]), dtype=np.float64)
        values[missing] = np.nan_to_num(p.mean(axis=-1) if p.ndim == 2 else p)
    else:
        values[missing] = 0.0
    log.info("%d of %d cells beyond the data's coverage: the prior's values there (%s)", int(missing.sum()),
             missing.size, rec.prior)
    state = np.where(missing, CellState.MEASURED, m.state).astype(np.uint8)
    return BRDFMatrix(m.resolution, m.max_zenith_deg, values, np.where(missing, 0, m.count), m.variance, state,
                      m.isotropic, m.reciprocal, m.parametrization)


def table_filled_from_prior(rec, table):
    """(table, bins filled): an isotropic table of the reconstruction with the bins it has no
    value for — uncovered, or with a centre beyond the zenith limit while pairs inside the
    limit fall into them — set to the fitted prior's value at their centres, as
    :func:`filled_from_prior` does for a matrix. Bins with no valid pair at all (a centre
    below the horizon) stay empty. Without a prior, nothing is filled."""
    from processing.isotropic import IsotropicTable
    from processing.matrix import CellState

    if rec.prior is None:
        return table, 0
    wi, wo, _ = IsotropicTable.centres(table.values.shape, table.reciprocal, 90.0)
    above = (wi[..., 2] > 0) & (wo[..., 2] > 0)
    fill = (table.state != CellState.MEASURED) & above
    if not fill.any():
        return table, 0
    values = table.values.copy()
    p = np.asarray(rec.prior.eval(wi[fill], wo[fill]), dtype=np.float64)
    values[fill] = np.nan_to_num(p.mean(axis=-1) if p.ndim == 2 else p)
    state = np.where(fill, CellState.MEASURED, table.state).astype(np.uint8)
    log.info("MERL table: %d of %d bins without data (beyond the coverage or the %g deg zenith limit) take the "
             "prior's values", int(fill.sum()), fill.size, rec.max_zenith_deg)
    return IsotropicTable(values, np.where(fill, 0, table.count), table.variance, state, reciprocal=table.reciprocal,
                          mirror=table.mirror, max_zenith_deg=90.0, n_samples=table.n_samples,
                          name=table.name), int(fill.sum())


@dataclass(frozen=True)
class FilledFromPrior:
    """The reconstruction where it has a value, its fitted prior where it has none (beyond
    the samples' coverage or the zenith limit): what a renderer's table needs at every node,
    as :func:`filled_from_prior` gives a matrix. Without a prior, the holes stay NaN."""

    rec: object

    def eval(self, wi, wo):
        f = np.asarray(self.rec.eval(wi, wo), dtype=np.float64)
        prior = getattr(self.rec, "prior", None)
        hole = np.isnan(f)
        if prior is None or not hole.any():
            return f
        wi, wo = np.broadcast_arrays(np.asarray(wi, dtype=np.float64), np.asarray(wo, dtype=np.float64))
        p = np.asarray(prior.eval(wi[hole], wo[hole]), dtype=np.float64)
        f[hole] = p.mean(axis=-1) if p.ndim == 2 else p
        return f


#: The export's table sizes, coarse to fine; the coarsest within the target is written, the
#: finest when none is (processing.rgl_bsdf; its cost and error: docs/export.md).
EXPORT_LADDER = ((32, 48), (64, 96), (96, 144))
#: The export of a grid campaign (made from the judge's reference reconstruction, not from the
#: products' own source) stops at the second size: measured on the demo's adaptive folder,
#: (64, 96) is 1.40 % from the truth (floor 1.04 %) in 1.4 s, (96, 144) 1.17 % (0.72 %) in 4.7 s.
GRID_EXPORT_SIZES = 2


def write_export(path, reference, *, isotropic: bool, judge: ProductJudge, target: float | None, truth=None,
                 description: str = "", sizes: int = len(EXPORT_LADDER)):
    """``brdf.bsdf`` (the RGL tensor format Mitsuba 3 and pbrt-v4 load) from the reference
    reconstruction, at the coarsest size of :data:`EXPORT_LADDER` whose error against it is
    within ``target`` (the finest when none is); judged as the renderer reads it
    (:class:`processing.rgl_bsdf.RGLBSDF`).
    Returns (ProductError, the sizes written)."""
    import tempfile
    from dataclasses import replace
    from pathlib import Path

    from processing.rgl_bsdf import ANISOTROPIC_RESOLUTION, ISOTROPIC_RESOLUTION, RGLBSDF, write_rgl_bsdf

    base = ISOTROPIC_RESOLUTION if isotropic else ANISOTROPIC_RESOLUTION
    ladder = EXPORT_LADDER[:sizes] if isotropic else ((base.theta_i, base.warp),)
    path = Path(path)
    kept = None
    for slices, warp in reversed(ladder):  # finest first, coarser while the target holds (as the textures)
        size = replace(base, theta_i=slices, warp=warp)
        trial = path.with_name(f".{path.name}.{slices}x{warp}")
        write_rgl_bsdf(trial, FilledFromPrior(reference), isotropic=isotropic, description=description,
                       resolution=size, missing="nearest", overwrite=True)
        values = judge.at(RGLBSDF.from_file(trial))
        floor = None
        if truth is not None:
            with tempfile.TemporaryDirectory() as tmp:
                tpath = write_rgl_bsdf(Path(tmp) / "truth.bsdf", truth, isotropic=isotropic, resolution=size)
                floor = judge.at(RGLBSDF.from_file(tpath))
        e = judge.judge(path.name, values, floor_values=floor)
        reached = target is not None and e.against_reconstruction <= target
        if kept is None or reached:
            if kept is not None:
                kept[2].unlink()
            kept = (e, {"theta_i": slices, "warp": warp, "phi_i": size.phi_i if not isotropic else 1}, trial)
        else:
            trial.unlink()
        if not reached:
            break
    assert kept is not None  # the ladder has a size
    kept[2].replace(path)
    return kept[0], kept[1]


def _reaches_somewhere(matrices) -> bool:
    from processing.matrix import CellState

    return any(np.any(m.state == CellState.MEASURED) for m in matrices.values())


def describe_error(e: dict) -> str:
    """A product's summary entry (:meth:`ProductError.to_json`) as one phrase: the held-out
    error, the format floor (or the error against the reconstruction), the true error."""
    head = f"{e['held_out']:.2%}" if e.get("held_out") is not None else f"unknown ({e.get('note')})"
    extra = []
    if e.get("floor") is not None:
        extra.append(f"format floor {e['floor']:.2%} ({e['floor_source']})")
    elif e.get("against_reconstruction"):
        extra.append(f"{e['against_reconstruction']:.2%} against the reconstruction")
    if e.get("truth") is not None:
        extra.append(f"true {e['truth']:.2%}")
    if e.get("coverage") is not None and e["coverage"] < 1.0:
        extra.append(f"judged over {e['coverage']:.2%} of the pairs, the rest beyond the data"
                     + (f" (true over all {e['truth_all']:.2%})" if e.get("truth_all") is not None else ""))
    return head + (f"  [{'; '.join(extra)}]" if extra else "")


def product_facts(summary) -> list[str]:
    """The report's first lines: every product with its stated error."""
    products = summary.get("products") or {}
    if not products:
        return []
    sim = " (simulated: the true errors are against the simulator's BRDF)" if summary.get("simulated") else ""
    return [f"product errors at 20,000 random direction pairs (uniform in solid angle, cos²θi-weighted), estimated "
            f"from data each product did not see{sim}: "
            + "; ".join(f"{name} {describe_error(e)}" for name, e in products.items())]
