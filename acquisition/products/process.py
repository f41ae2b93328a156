"""A campaign folder turned into ``DIR/products/``: :func:`process_folder`, what ``gonio
process`` runs (:mod:`acquisition.cli.process`, where the stages and the calibrations it
looks for are described).

Each stage — samples (:mod:`acquisition.reduction.reduce`), the matrix (``matrix.npz``), the
factorization (``textures.exr``), the model fits (``fits.json``), the report
(:mod:`acquisition.products.report`) — is skipped when its inputs and settings are unchanged since
the last run (``products/manifest.json``). The calibrations are resolved by id
(:func:`resolve_calibrations`) and compared by content, not by path.
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from acquisition.campaign import Campaign, journal_campaign
from acquisition.methods import Method, method_for
from acquisition.products.staging import (
    check_replaceable,
    holding_products,
    leftovers,
    products_folder,
    recover,
    staged_products,
)
from acquisition.reduction.reduce import CampaignSamples, load_samples
from acquisition.run.journal import Journal, write_file_atomically
from processing.matrix import BRDFMatrix, CellState

log = logging.getLogger(__name__)

METHODS = ("svd", "randomized", "lanczos")
#: How the matrix comes from the samples (ProcessSettings.reconstruction).
RECONSTRUCTIONS = ("binned", "scattered")
#: The most texture pairs the automatic choice of J tries.
MAX_TERMS = 64
#: The textures' target against the reference reconstruction when the data cannot tell
#: the measurement's own error (acquisition.products.judgement.TARGET_FRACTION of it otherwise).
DEFAULT_TEXTURE_TARGET = 0.01


@dataclass(frozen=True)
class ProcessSettings:
    terms: int | None = None  # None: the fewest reaching the target (acquisition.products.judgement)
    target_error: float | None = None
    method: str = "svd"
    resolution: int | None = None  # default: the campaign grid's (a half-diff design: its theta_h_steps)
    pixels: bool = False  # camera campaigns: every super-pixel a sample (else the central ROI)
    stride: int = 4  # with pixels: every stride-th super-pixel in each direction
    camera_file: str | None = None  # with pixels: the camera calibration (intrinsics)
    pose_file: str | None = None  # with pixels: the sample's pose calibration (else the nominal pose)
    white_file: str | None = None  # a white calibration (constant or BRF table)
    drift_file: str | None = None  # a lamp-drift calibration (instead of interpolating the whites)
    dark_file: str | None = None  # camera: dark calibration (read noise)
    linearity_file: str | None = None  # camera: linearity calibration (conversion gain)
    #: A fully filled matrix larger than this factorizes out of core (dask.array's
    #: randomized SVD); default: a quarter of the machine's memory.
    memory_limit_bytes: int | None = None
    #: Use the calibrations in force at run time (the journal's ids) for the kinds not given.
    run_calibrations: bool = True
    #: The matrix's parametrization ("standard", "half-diff"); None: choose (processing.representation).
    parametrization: str | None = None
    #: The factorization's domain ("linear", "log"); None: choose.
    domain: str | None = None
    #: Also write products/brdf.binary (MERL) from the samples binned in an isotropic
    #: (θh, θd, φd) table of this shape; None: not written.
    merl_shape: tuple[int, int, int] | None = None
    #: How the matrix (and the MERL table) come from the samples: "binned" (the samples
    #: averaged in their cells), "scattered" (processing.scattered: the BRDF reconstructed
    #: from the samples, evaluated at the cell centres); None: "scattered" for the designs
    #: whose samples sit on no grid (adaptive, fly scans), else "binned".
    reconstruction: str | None = None

    def __post_init__(self):
        if self.stride < 1:
            raise ValueError(f"--stride {self.stride}: must be >= 1")
        if not self.pixels and (self.camera_file or self.pose_file):
            raise ValueError("--camera and --pose apply to per-pixel processing (--pixels)")
        if self.pixels and (self.white_file or self.drift_file or self.dark_file or self.linearity_file):
            raise ValueError("--white, --drift, --dark and --linearity apply to the ROI reduction; "
                             "per-pixel processing (--pixels) does not take them yet")
        if self.method not in METHODS:
            raise ValueError(f"--method {self.method!r}: expected one of {', '.join(METHODS)}")
        if self.terms is not None and self.terms < 1:
            raise ValueError(f"--terms {self.terms}: need at least one texture pair")
        if self.target_error is not None and not 0 < self.target_error < 1:
            raise ValueError(f"--target-error {self.target_error}: expected a relative error in (0, 1)")
        if self.resolution is not None and not 1 <= self.resolution <= 256:  # 0 would be taken as "the campaign's"
            raise ValueError(f"--resolution {self.resolution}: expected an integer in [1, 256]")
        from processing.parametrization import PARAMETRIZATIONS
        from processing.representation import DOMAINS

        if self.parametrization is not None and self.parametrization not in PARAMETRIZATIONS:
            raise ValueError(f"--parametrization {self.parametrization!r}: expected one of "
                             f"{', '.join(PARAMETRIZATIONS)} (or auto)")
        if self.domain is not None and self.domain not in DOMAINS:
            raise ValueError(f"--domain {self.domain!r}: expected one of {', '.join(DOMAINS)} (or auto)")
        if self.reconstruction is not None and self.reconstruction not in RECONSTRUCTIONS:
            raise ValueError(f"--reconstruction {self.reconstruction!r}: expected one of {', '.join(RECONSTRUCTIONS)} "
                             "(or auto)")


#: Calibration kinds processing applies -> the setting (and ``gonio process`` flag) that names one.
CALIBRATION_SETTINGS = {"camera": "camera_file", "pose": "pose_file", "white": "white_file", "drift": "drift_file",
                        "dark": "dark_file", "linearity": "linearity_file"}
_PIXEL_KINDS = ("camera", "pose")


def calibration_search_path(folder: Path) -> list[Path]:
    """Where the calibrations in force at run time are looked for, in order."""
    from calibration.files import calibrations_folder

    out: list[Path] = []
    for p in (calibrations_folder(folder), calibrations_folder(folder.resolve().parent),
              calibrations_folder(Path.cwd())):
        if p.resolve() not in [q.resolve() for q in out]:
            out.append(p)
    return out


def find_calibration(cal_id: str, folders: list[Path]) -> Path | None:
    """The file of calibration ``cal_id`` in ``folders``: ``<id>.toml``, else any ``*.toml``
    whose header says that id."""
    import tomllib

    for f in folders:
        if (f / f"{cal_id}.toml").is_file():
            return f / f"{cal_id}.toml"
    for f in folders:
        for path in sorted(f.glob("*.toml")) if f.is_dir() else ():
            try:
                if tomllib.loads(path.read_text(encoding="utf-8")).get("calibration", {}).get("id") == cal_id:
                    return path
            except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
                continue
    return None


def resolve_calibrations(folder: Path, settings: ProcessSettings) -> ProcessSettings:
    """``settings`` with the calibrations in force at run time filled in for the kinds that
    apply (camera and pose with ``pixels``, the radiometric ones without) and were not given."""
    from dataclasses import replace

    if not settings.run_calibrations:
        return settings
    with Journal.open(folder, read_only=True) as j:
        ids = sorted({i for r in j.rows() for i in r.calibration_ids})
    by_kind: dict[str, list[str]] = {}
    for cal_id in ids:
        by_kind.setdefault(cal_id.split("-", 1)[0], []).append(cal_id)
    # setting -> file; Any: replace(**found) takes any field, mypy cannot tie names to fields
    found: dict[str, Any] = {}
    folders = calibration_search_path(folder)
    for kind, kind_ids in by_kind.items():
        name = CALIBRATION_SETTINGS.get(kind)
        flag = f"--{kind}"
        if name is None or getattr(settings, name):
            continue  # not one processing applies (e.g. zero offsets: in the rig already), or overridden
        if (kind in _PIXEL_KINDS) != settings.pixels:
            if kind not in _PIXEL_KINDS:
                log.info("%s calibration %s (in force at run time) not applied: per-pixel processing does not take "
                         "radiometric calibrations yet", kind, kind_ids[0])
            continue
        if len(kind_ids) > 1:
            raise ValueError(f"{folder}: rows were measured under {len(kind_ids)} {kind} calibrations "
                             f"({', '.join(kind_ids)}); give {flag} CAL.toml")
        path = find_calibration(kind_ids[0], folders)
        if path is None:
            raise ValueError(f"{folder}: {kind} calibration {kind_ids[0]} (in force at run time) not found in "
                             f"{', '.join(str(f) for f in folders)}; give {flag} CAL.toml (or --no-run-calibrations)")
        log.info("%s calibration %s (in force at run time): %s", kind, kind_ids[0], path)
        found[name] = str(path)
    return replace(settings, **found) if found else settings


def _file_digest(path: str) -> str:
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError as exc:
        raise ValueError(f"{path}: cannot read the calibration ({exc.strerror or exc})") from None


#: The products' own version: raised when what gonio process writes changes (2: every
#: product's error stated, the export, the previews), so that products an older gonio
#: wrote are made anew rather than reported as up to date.
PRODUCTS_VERSION = 2


def reuse_key(folder: Path, settings: ProcessSettings) -> str:
    """What the products depend on: the journal's contents, the settings, the calibration
    files by content (the same file moved elsewhere is the same calibration; an edited one is
    not), and :data:`PRODUCTS_VERSION`."""
    values = dict(settings.__dict__)
    for name in CALIBRATION_SETTINGS.values():
        if values[name]:
            values[name] = "sha256:" + _file_digest(values[name])
    return hashlib.sha256(json.dumps([_journal_digest(folder), values, PRODUCTS_VERSION],
                                     sort_keys=True).encode()).hexdigest()


def _journal_digest(folder: Path) -> str:
    with Journal.open(folder, read_only=True) as j:
        h = hashlib.sha256(j.meta()["campaign_fingerprint"].encode())
        for r in j.rows():
            h.update(json.dumps([r.seq, r.readings, r.t_start_s]).encode())
    return h.hexdigest()


def process_folder(folder: str | Path, settings: ProcessSettings = ProcessSettings(), *, scheduler=None,
                   products: str | Path | None = None) -> dict:
    """Run the stages; returns the summary written to ``report.md`` and the manifest.

    ``scheduler``: a Dask scheduler address (or Client) for the per-capture work; where the
    work runs does not change the results, so it is not part of the reuse key. ``products``:
    where the products go (default ``DIR/products``; :func:`products_folder`) — the campaign
    folder itself is only read, so an archived, read-only one is processed into another.
    The products folder is ``gonio process``'s own: every run builds a new one beside it and
    swaps it in whole (:mod:`acquisition.products.staging`), so a run killed at any moment
    leaves the previous products as they were; an ``--out`` holding anything but products is refused.
    """
    folder = Path(folder)
    Journal.open(folder, read_only=True).close()  # a clear error for a folder that holds no campaign
    out, products = products, products_folder(folder, products)
    check_replaceable(products, "--out" if out is not None else None)  # replaced whole: never someone's other folder
    settings = resolve_calibrations(folder, settings)
    key = reuse_key(folder, settings)
    if not leftovers(products) and (summary := _up_to_date(products, key)) is not None:
        return summary  # nothing touched
    with holding_products(products):  # one update at a time; what a killed run left is the holder's to tidy
        recover(products)
        if (summary := _up_to_date(products, key)) is not None:
            return summary
        with staged_products(products) as stage:  # built beside, swapped in whole: a kill leaves the old products
            summary = _write_products(folder, settings, key, stage, scheduler)
    return summary


def _up_to_date(products: Path, key: str) -> dict | None:
    """The last run's summary if its products are those of ``key`` and all there, else None."""
    manifest_path = products / "manifest.json"
    old = json.loads(manifest_path.read_text()) if manifest_path.exists() else {}
    if old.get("key") == key and all((products / f).exists() for f in old.get("files", [])):
        log.info("products are up to date (same journal, settings and calibrations): nothing to do")
        return old["summary"]
    return None


def _write_products(folder: Path, settings: ProcessSettings, key: str, products: Path, scheduler) -> dict:
    """The stages, every product written into ``products``: the staging folder that
    :func:`process_folder` swaps into place whole (:mod:`acquisition.products.staging`)."""
    t0 = time.perf_counter()
    s = _pixel_samples(folder, settings, scheduler) if settings.pixels else load_samples(folder, scheduler=scheduler,
                                                                                       **_calibrations(settings))
    meta, campaign = s.meta or {}, s.campaign
    method = method_of(campaign)
    how = settings.reconstruction or method.reconstruction
    max_zenith = float(campaign.grid.max_zenith_deg) if campaign is not None else 90.0
    ok = s.brdf.valid
    inside = (s.theta_i <= max_zenith) & (s.theta_o <= max_zenith)
    if settings.pixels and np.any(ok & ~inside):  # a pixel's own direction may lie past the grid's edge
        log.info("%d per-pixel samples beyond the grid's %g deg zenith left out", int(np.sum(ok & ~inside)), max_zenith)
        ok = ok & inside
    from acquisition.products.judgement import (
        TARGET_FRACTION,
        choose_textures,
        judge_matrix,
        judge_merl,
        judge_textures,
        make_judge,
        reference_reconstruction,
        sample_groups,
        simulated_truth,
        texture_score,
    )
    from drivers.kinematics import directions
    from processing.representation import DOMAINS

    rec = _scattered(s, ok, max_zenith, campaign, method) if how == "scattered" else None
    truth = simulated_truth(meta)
    reference = reference_reconstruction(s, ok, rec, max_zenith)
    judge = make_judge(s, ok, reference, sample_groups(s, ok, method.scan.groups(s)), max_zenith, truth)
    # the reconstruction is a product only when the products come from it; else the judge's tool
    errors = {"reconstruction" if rec is not None else "reference reconstruction":
              judge.judge("reconstruction", judge.at(reference), tabulated=False)}
    measured = next(iter(errors.values())).held_out
    target = settings.target_error
    if target is None and settings.terms is None:
        target = TARGET_FRACTION * measured if measured else DEFAULT_TEXTURE_TARGET
    samples = (directions(s.phi_i[ok], s.theta_i[ok]), directions(s.phi_o[ok], s.theta_o[ok]), s.brdf.f_r[ok])
    if rec is not None:
        tex = choose_textures(rec, judge, terms=settings.terms, target=target, resolution=settings.resolution,
                              parametrizations=_parametrizations(settings),
                              domains=[settings.domain] if settings.domain else DOMAINS, method=settings.method,
                              max_zenith_deg=max_zenith)
        choice, R, matrices = tex.choice, tex.resolution, dict(tex.matrices)
        textures_note = {"resolution": R, "target": target, "reached": tex.reached, "tried": tex.tried}
        if "standard" not in matrices:  # the report's slices are in (ωi, ωo); R⁴ evaluations: at most this R
            from acquisition.products.judgement import STANDARD_MAX_RESOLUTION

            matrices["standard"] = rec.to_matrix(min(R, STANDARD_MAX_RESOLUTION), max_zenith_deg=max_zenith)
    else:
        grid_r = settings.resolution or (method.matrix_resolution(campaign) if campaign is not None else None)
        if grid_r is None:
            raise ValueError(f"{folder}: the campaign lists explicit angles; give --resolution R for the matrix")
        R = grid_r
        variances = s.brdf.sigma[ok] ** 2
        matrices = {name: BRDFMatrix.from_samples(
            R, s.phi_i[ok], s.theta_i[ok], s.phi_o[ok], s.theta_o[ok], s.brdf.f_r[ok],
            variances=variances if np.all(np.isfinite(variances)) else None, isotropic=s.isotropic,
            reciprocal=s.reciprocal, max_zenith_deg=max_zenith, parametrization=name)
            for name in _parametrizations(settings)}  # the standard one always: the report's slices are in (ωi, ωo)
        # ranked by the textures' held-out error; a target is the matrix's own error (binning is not J's to fix)
        choice = _factorize(matrices, settings, samples, judge=texture_score(judge, max_zenith, binned=True),
                            target=target)
        textures_note = {"resolution": R, "target": target,
                         "reached": target is None or choice.chosen.target_score <= target * (1 + 1e-12)}
    files = []
    for name, mp in matrices.items():
        files.append(matrix_file(name))
        write_matrix(products / files[-1], mp)
    m = matrices["standard"]
    states = {st.name.lower(): float(m.fraction(st)) for st in CellState}
    log.info("matrix %dx%d: %s", m.values.shape[0], m.values.shape[1],
             ", ".join(f"{k} {v:.1%}" for k, v in states.items()))
    for name, mp in matrices.items():
        errors[matrix_file(name)] = judge_matrix(matrix_file(name), mp, judge, truth)
    fac, chosen = choice.factorization, choice.chosen
    try:
        from processing.textures import write_textures

        write_textures(products / "textures.exr", fac, max_zenith_deg=max_zenith, source=f"campaign {s.campaign_name}",
                       parametrization=chosen.parametrization)
        files.append("textures.exr")
        errors["textures.exr"] = judge_textures(fac, choice.matrix, chosen, judge, truth)
    except ImportError:
        log.warning("OpenEXR is not installed (pip install 'gonio[exr]'): textures not written")

    merl = None
    if settings.merl_shape is not None:
        merl = _write_merl(products / "brdf.binary", s, ok, settings.merl_shape, max_zenith, folder, rec)
        files.append("brdf.binary")
        errors["brdf.binary"] = judge_merl(products / "brdf.binary", judge, truth)

    from acquisition.products.judgement import EXPORT_LADDER, GRID_EXPORT_SIZES, write_export

    errors["brdf.bsdf"], export_size = write_export(
        products / "brdf.bsdf", reference, isotropic=s.isotropic, judge=judge, target=target, truth=truth,
        sizes=len(EXPORT_LADDER) if rec is not None else GRID_EXPORT_SIZES,
        description=f"gonio: campaign {s.campaign_name}, {int(ok.sum())} samples, "
                    f"{'the' if rec is not None else 'a'} scattered reconstruction")
    files.append("brdf.bsdf")
    fits, models = _fits(s, weighting="solid-angle" if settings.pixels else "grid")
    write_file_atomically(products / "fits.json", json.dumps(fits, indent=1).encode())
    files.append("fits.json")
    for name, model in models.items():
        errors[f"fits.json {name}"] = judge.judge(f"fits.json {name}", judge.at(model), tabulated=False)
    for name, e in errors.items():
        log.info("%s: %s", name, e.describe())
    summary = {
        "campaign": s.campaign_name,
        "samples": int(ok.sum()),
        "resolution": int(R),
        "cells": states,
        "products": {name: e.to_json() for name, e in errors.items()},
        "textures": textures_note,
        "export": {"file": "brdf.bsdf", "format": "RGL tensor (Dupuy & Jakob 2018; Mitsuba 3 and pbrt-v4 'measured')",
                   "from": "reconstruction" if rec is not None else "reference reconstruction", **export_size},
        "simulated": truth is not None,
        "factorization": {"method": fac.method, "terms": int(fac.terms), "relative_error": float(fac.relative_error),
                          "sample_error": chosen.sample_error if np.isfinite(chosen.sample_error) else None,
                          "product_error": _finite(chosen.product_error),
                          "format_error": _finite(chosen.format_error),
                          "singular_values": [float(v) for v in np.ravel(fac.singular_values)],
                          "seconds": float(fac.seconds),
                          "parametrization": chosen.parametrization, "domain": chosen.domain, "fit": chosen.fit,
                          "why": choice.why,
                          "candidates": [{"parametrization": c.parametrization, "domain": c.domain, "fit": c.fit,
                                          "method": c.method, "terms": c.terms,
                                          "relative_error": c.relative_error if c.ok else None,
                                          "sample_error": c.sample_error if np.isfinite(c.sample_error) else None,
                                          "product_error": _finite(c.product_error),
                                          "format_error": _finite(c.format_error),
                                          "seconds": c.seconds if c.ok else None, "note": c.note}
                                         for c in choice.candidates]},
        "fits": fits,
        "seconds": time.perf_counter() - t0,
        "reconstruction": {"method": how, **({} if rec is None else {
            "error_estimate": _finite(rec.error_estimate()), "neighbours": int(rec.neighbours),
            "prior": repr(rec.prior) if rec.prior is not None else None})},
    }
    if merl is not None:
        summary["merl"] = merl
    from acquisition.products.report import previews

    summary["preview"] = previews(products, files, reference, models, truth, rec is not None)
    files += _report(folder, summary, products)
    write_file_atomically(products / "manifest.json",
                          json.dumps({"key": key, "files": files, "summary": summary}, indent=1).encode())
    return summary


def method_of(campaign: Campaign | None) -> Method:
    """A processed campaign's method; a campaign built in Python (no text in its journal) is
    processed as the uniform grid measured stop-and-go."""
    return method_for(campaign if campaign is not None else Campaign("<python>"))


def _scattered(s: CampaignSamples, ok, max_zenith: float, campaign: Campaign | None, method: Method):
    """The BRDF reconstructed from the valid samples (processing.scattered, a fitted prior);
    a staged design's own (an adaptive campaign's lobe-warped one,
    :func:`acquisition.designs.adaptive_stages.assess`), the one its decisions saw."""
    from processing.scattered import ScatteredBRDF

    own = method.reconstruct(campaign, s) if campaign is not None else None
    if own is not None:
        log.info("reconstructed %d samples as the %s design does (%s)", int(ok.sum()), method.design, own)
        return own
    groups = method.scan.groups(s)  # a fly scan's whole sweeps left out together (a path predicts itself too well)
    rec = ScatteredBRDF.from_samples(s.phi_i[ok], s.theta_i[ok], s.phi_o[ok], s.theta_o[ok], s.brdf.f_r[ok],
                                     isotropic=s.isotropic, reciprocal=s.reciprocal, prior="fit",
                                     max_zenith_deg=max_zenith, groups=None if groups is None else groups[ok])
    log.info("reconstructed from %d scattered samples (%s); leave-one-out error estimate %.3g", int(ok.sum()), rec,
             rec.error_estimate())
    return rec


def _finite(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def _write_merl(path: Path, s: CampaignSamples, ok, shape, max_zenith: float, folder: Path, rec=None) -> dict:
    """The samples binned in an isotropic (θh, θd, φd) table (processing.isotropic) — or the
    scattered reconstruction ``rec`` at its bin centres — resampled to a MERL file; bins
    without data are MERL's no-measurement marker."""
    from processing.isotropic import IsotropicTable
    from processing.matrix import CellState as State
    from processing.merl import write_merl

    if not s.isotropic:
        raise ValueError(f"{folder}: --merl: a MERL table is isotropic, and the campaign does not declare "
                         "[symmetry] isotropic = true")
    filled_bins = 0
    if rec is not None:
        from acquisition.products.judgement import table_filled_from_prior

        table, filled_bins = table_filled_from_prior(rec, rec.to_isotropic_table(shape))
    else:
        table = IsotropicTable.from_samples(s.phi_i[ok], s.theta_i[ok], s.phi_o[ok], s.theta_o[ok], s.brdf.f_r[ok],
                                            shape=shape, reciprocal=s.reciprocal, max_zenith_deg=max_zenith)
    write_merl(path, table, overwrite=True)
    filled = {st.name.lower(): float(table.fraction(st)) for st in State if table.fraction(st)}
    log.info("MERL table %s from a %s isotropic table (%s)", path, "x".join(map(str, shape)),
             ", ".join(f"{k} {v:.1%}" for k, v in filled.items()))
    return {"file": path.name, "shape": list(shape), "bins": filled, "filled_from_prior": filled_bins}


def run_time_calibrations(folder: Path) -> dict:
    """The radiometric calibrations in force at run time (:func:`resolve_calibrations`), as
    :func:`~acquisition.reduction.reduce.load_samples`' arguments: the f_r that ``gonio process`` computes
    by default (``gonio export`` uses it too)."""
    return _calibrations(resolve_calibrations(Path(folder), ProcessSettings()))


def _calibrations(settings: ProcessSettings) -> dict:
    """The radiometric calibrations named in the settings, as load_samples' arguments."""
    out: dict[str, Any] = {}
    if settings.white_file:
        from calibration.flatfield import load_white

        out["white"] = load_white(settings.white_file)
    if settings.drift_file:
        from calibration.drift import load_drift

        out["drift"] = load_drift(settings.drift_file)
    if settings.dark_file or settings.linearity_file:
        from calibration.dark import CameraDark, load_dark
        from calibration.linearity import capture_settings, load_linearity

        dark = load_dark(settings.dark_file) if settings.dark_file else None
        # a meter's dark has no read noise: capture_settings takes a camera's alone (it passed over a meter's)
        out["capture_settings"] = capture_settings(
            dark if isinstance(dark, CameraDark) else None,
            load_linearity(settings.linearity_file) if settings.linearity_file else None)
    return out


def _memory_bytes() -> int:
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # not POSIX: assume a modest machine
        return 8 << 30


def matrix_file(parametrization: str) -> str:
    """The products file of the matrix in ``parametrization`` (``matrix.npz``: the standard one)."""
    return "matrix.npz" if parametrization == "standard" else f"matrix-{parametrization}.npz"


def write_matrix(path: Path, m: BRDFMatrix) -> None:
    buf = io.BytesIO()
    np.savez_compressed(buf, values=m.values, count=m.count, variance=m.variance, state=m.state,
                        resolution=m.resolution, max_zenith_deg=m.max_zenith_deg, parametrization=m.parametrization)
    write_file_atomically(path, buf.getvalue())


def _parametrizations(settings: ProcessSettings) -> list[str]:
    from processing.parametrization import PARAMETRIZATIONS

    if settings.parametrization is None:
        return list(PARAMETRIZATIONS)
    return list(dict.fromkeys(["standard", settings.parametrization]))


def _factorize(matrices: dict[str, BRDFMatrix], settings: ProcessSettings, samples=None, *, judge=None,
               target: float | None = None):
    """The representation chosen among the parametrizations and domains asked for
    (:mod:`processing.representation`); a fully filled standard matrix beyond the memory
    limit goes out of core in the linear domain instead (nothing else fits)."""
    from processing.representation import DOMAINS, Candidate, Choice, choose_representation

    m = matrices["standard"]
    out_of_core = _factorize_out_of_core(m, settings)
    if out_of_core is not None:
        c = Candidate("standard", "linear", "direct", int(out_of_core.terms), float(out_of_core.relative_error),
                      float(out_of_core.seconds), out_of_core.method)
        return Choice(m, out_of_core, c, (c,), "the matrix exceeds the memory limit: out of core, standard, linear")
    names = [settings.parametrization] if settings.parametrization else list(matrices)
    terms = settings.terms
    if terms is None:  # the fewest terms reaching the target, at most as many as the matrix allows
        terms = min(MAX_TERMS, *m.values.shape)
    return choose_representation({n: matrices[n] for n in names}, terms=terms,
                                 target_error=target if settings.terms is None or settings.target_error else None,
                                 method=settings.method, domains=[settings.domain] if settings.domain else DOMAINS,
                                 samples=samples, judge=judge, or_best=settings.target_error is None)


def _factorize_out_of_core(m: BRDFMatrix, settings: ProcessSettings):
    """For a fully filled matrix beyond the memory limit, the out-of-core factorization; else None."""
    limit = settings.memory_limit_bytes or _memory_bytes() // 4
    # the in-memory solvers hold several N×N work arrays; the out-of-core one a few blocks
    if m.values.nbytes * 6 > limit and not np.any(m.state == CellState.MISSING) and settings.terms:
        try:
            import dask.array as da

            from processing.out_of_core import factorize_out_of_core
        except ImportError:
            log.warning("the matrix is large but dask is not installed (pip install 'gonio[cluster]'): in memory")
        else:
            log.info("matrix of %.1f GB: factorizing out of core (dask.array randomized SVD)", m.values.nbytes / 1e9)
            return factorize_out_of_core(da.from_array(m.values, chunks=(max(1, len(m.values) // 8), -1)),
                                         settings.terms)
    return None


def _pixel_samples(folder: Path, settings: ProcessSettings, scheduler) -> CampaignSamples:
    """Per-pixel samples of a camera campaign, in the shape of :func:`load_samples`' result."""
    from acquisition.reduction.reduce_pixels import load_pixel_samples
    from processing.photocell import PhotocellBRDF

    camera = None
    if settings.camera_file:
        from calibration.camera import load_camera

        camera = load_camera(settings.camera_file)
    pose = None
    if settings.pose_file:
        from calibration.pose import load_pose

        pose = load_pose(settings.pose_file)
    p = load_pixel_samples(folder, stride=settings.stride, camera=camera, pose=pose, scheduler=scheduler)
    with Journal.open(folder, read_only=True) as j:
        meta = j.meta()
    campaign = journal_campaign(meta, folder)
    return CampaignSamples(p.phi_i, p.theta_i, p.phi_o, p.theta_o, np.zeros(len(p.f_r)),
                           PhotocellBRDF(p.f_r, p.sigma, np.isfinite(p.f_r)), bool(campaign and campaign.isotropic),
                           bool(campaign and campaign.reciprocal), meta.get("campaign_name", ""), campaign=campaign,
                           meta=meta)


def _fits(s, weighting: str = "grid") -> tuple[dict, dict]:
    """fits.json's content, and the fitted models by name (to judge them)."""
    from drivers.kinematics import directions
    from processing.fit import fit_cook_torrance, fit_modified_phong

    ok = s.brdf.valid  # negative values are noise around small f_r: dropping them would bias the fit
    wi, wo = directions(s.phi_i[ok], s.theta_i[ok]), directions(s.phi_o[ok], s.theta_o[ok])
    f, sigma = s.brdf.f_r[ok], s.brdf.sigma[ok]
    # without an estimate for every sample (one repeat) the fit is unweighted
    sigma = sigma if np.all(np.isfinite(sigma) & (sigma > 0)) else None
    out: dict[str, dict[str, Any]] = {}
    models = {}
    for name, fitter in (("ModifiedPhong", fit_modified_phong), ("CookTorrance", fit_cook_torrance)):
        try:
            r = fitter(wi, wo, f, sigma=sigma, weighting=weighting)
        except ValueError as exc:
            out[name] = {"error": str(exc)}
            continue
        out[name] = {"params": {k: np.asarray(v).tolist() for k, v in r.params.items()},
                     "uncertainties": {k: np.asarray(v).tolist() for k, v in r.uncertainties.items()},
                     "residual_rms": float(r.residual_rms), "singular": bool(r.singular), "samples": int(r.n_samples)}
        models[name] = r.model
    return out, models


def _report(folder: Path, summary: dict, products: Path) -> list[str]:
    """The report stage: ``report.md`` with its figures (:func:`acquisition.products.report.folder_report`);
    returns the files written, relative to ``products``."""
    from acquisition.products.report import folder_report

    return folder_report(folder, summary, products=products)
