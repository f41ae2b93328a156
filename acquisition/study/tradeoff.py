"""The acquisition trade-off: planned hardware hours against the error of the measured BRDF.

For each setting — grid resolution R and symmetry reduction (the campaign's declared
symmetries, or none) — the campaign is planned on the rig (hours: the planner's estimate,
``plan.estimate["total_s"]``), simulated (:func:`acquisition.study.fast_study.simulate_plan`, the fast
path: the readings the simulated runner would journal, bit for bit, without the journal;
rigs it does not cover — cameras, changers, collision boxes — go through
:func:`~acquisition.run.staged.run_campaign` with ``simulate=True`` and
:func:`~acquisition.reduction.reduce.load_samples` into a temporary folder), and its BRDF samples are
binned into the symmetry-filled matrix (:meth:`processing.matrix.BRDFMatrix.from_samples`).
The simulator's sample (the rig's ``[sample]`` table,
:func:`simulator.sample.sample_from_table`) is the truth.

Reconstruction error (``error``), precisely: on a **validation set** of M direction pairs
(default M = 20,000, :func:`validation_pairs`) drawn once with a fixed seed, uniformly in
solid angle over the hemisphere up to the campaign's max zenith (cos θ uniform, φ uniform,
ωi and ωo independent) — the same pairs for every setting, finer than any design and
aligned with none (a grid-based reference would score a design on the same grid as exact).
f_m = f_r^true(ωi_m, ωo_m) (the mean over channels, as the photocell sees it). The estimate
f̂_m is the **bilinear interpolation of the measured matrix** between the coarse cell centres
(φ periodic, θ clamped to the first and last centre — the rule of
:class:`processing.textures.TextureBRDF`), in ωi and in ωo:

    f̂_m = Σ_cd p_mc q_md V_cd M_cd / Σ_cd p_mc q_md V_cd

with p_m, q_m the bilinear weights of ωi_m, ωo_m (:func:`bilinear_weights`) and V_cd = 1 for
MEASURED and SYMMETRY cells, 0 for MISSING ones — missing stencil cells are dropped and the
rest renormalized; a pair whose whole stencil is missing has no estimate. Then, with
weights w_m = cos²θi_m (uniform solid-angle samples make the sums Monte-Carlo estimates of
the integrals of the cosine-weighted L2 metric of Ngan, Durand & Matusik 2005 that
:mod:`processing.fit` minimizes) over the pairs C with an estimate:

    error = √(Σ_C w_m (f̂_m − f_m)²) / √(Σ_C w_m f_m²),   coverage = Σ_C w_m / Σ w_m.

(The metrics — validation set, lookups, errors — are :mod:`acquisition.study.tradeoff_metrics`,
re-exported here.) It measures what the measurement itself resolves — discretization, noise, drift and the
photocell's aperture together — without a rank truncation (a factorization can only add
to it). With 20,000 pairs its Monte-Carlo spread is about 1/√M ≈ 0.7 % of its value.

``reference_error`` is the former metric, kept as a second column: the same estimate and
weights on a fine reference grid of R_ref cells (default 24) — the N_ref² cell-centre pairs
(ωi_a, ωo_b), W_ab = Ω_a Ω_b cos²θi_a — which is exact for a design on that grid (or one
whose centres it contains). ``cell_error`` is the same metric at the coarse cell centres
against :func:`processing.matrix.brdf_matrix` (no interpolation): the noise level of the
setting.

Settings with more configurations than ``max_samples`` are planned but not simulated
(their errors are NaN, and the table and plot say so). A setting that fails (a budget below
the pilot, a design the rig leaves empty, a simulation that raises) is one row that says why
(``failed``): the study goes on, and what it writes holds the finished settings and a line
for each failed one.

**Designs.** The settings above are the uniform design (``design = "uniform"``). With
``half_diff_steps`` the study adds the half-diff design (:mod:`acquisition.designs`,
``[design] kind = "half-diff"``) at each step count N — θh = θd = φd = N steps (φh = N too
for an anisotropic campaign), the campaign's declared symmetry — planned, simulated and
scored the same way, except that its samples are binned into the half-diff matrix at R = N
(``BRDFMatrix.from_samples(..., parametrization="half-diff")``: rows ωh on the √θh grid,
columns ωd) and f̂_m is the same bilinear rule in the matrix's own vectors: (ωh, ωd) of each
validation pair on the (φh, √θh) and (φd, θd) cell centres (:func:`matrix_lookup`;
structurally empty and MISSING stencil cells dropped). The error, its weights and the
validation set are the same for every design. ``cell_error`` of a half-diff design weighs
its valid cell-pair centres by Ω_h Ω_d cos²θi.

With ``adaptive_budgets_h`` the study adds the adaptive design (:mod:`acquisition.designs.adaptive_stages`,
``[design] kind = "adaptive"``, ``budget_h``): its stages — pilot, fit, lobe-warped
placements, refinement where the data's own error estimate is largest — are decided on
simulated runs (:func:`acquisition.designs.adaptive_stages.adaptive_study`, the runner's own decisions);
its hours are the stages' planned ones. With ``fly`` every setting is also flown
(``[scan] mode = "fly"``, :mod:`acquisition.scans.fly`: runs of configurations along one joint
become paths swept while the detector streams; what has no such run stays a stop-and-go
point; the adaptive design's stages are sweeps, :func:`acquisition.designs.adaptive_fly.adaptive_fly_study`),
simulated by the fly runner itself (a segment is one journal transaction
and its readings are vectorized, so it needs no separate fast path) and reduced as
``gonio process`` reduces it (desmeared, :mod:`processing.smear`).

**Reconstruction from the scattered samples** (``scattered_error``): every design — also the
adaptive one and fly scans, whose samples sit on no grid — is scored by the BRDF
reconstructed from its own valid samples (:class:`processing.scattered.ScatteredBRDF`: local
regression in warped half/difference coordinates on a fitted Cook–Torrance prior), evaluated
at the same validation pairs with the same weights; pairs it does not cover are left out and
counted in ``scattered_coverage``. ``error_estimate`` is that reconstruction's leave-one-out
estimate, computed from the samples alone: what a real run can say of its own error.
"""

from __future__ import annotations

import json
import logging
import math
import tempfile
import time
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable, Sequence

from acquisition.campaign import Campaign, parse_campaign
from acquisition.designs import DESIGNS
from acquisition.methods import SCAN_MODES, Method, method_for
from acquisition.study.tradeoff_metrics import (
    DEFAULT_VALIDATION_PAIRS,
    DEFAULT_VALIDATION_SEED,
    bilinear_weights,
    cell_error,
    matrix_lookup,
    reconstruction_error,
    truth_at,
    truth_table,
    validation_error,
    validation_pairs,
)
from drivers.rig import RigConfig
from processing.matrix import BRDFMatrix, CellState

log = logging.getLogger(__name__)

__all__ = ["TradeoffRow", "tradeoff_study", "finished", "setting_label", "parse_resolutions", "parse_half_diff_steps",
           "parse_budgets", "parse_counts",
           "scattered_reconstruction", "bilinear_weights",
           "reconstruction_error",
           "cell_error", "validation_pairs", "matrix_lookup", "truth_at", "validation_error",
           "DEFAULT_RESOLUTIONS", "DEFAULT_REFERENCE_RESOLUTION", "DEFAULT_MAX_SAMPLES", "DEFAULT_VALIDATION_PAIRS",
           "DEFAULT_VALIDATION_SEED"]

#: Resolutions of ``gonio tradeoff`` by default: the demo campaign's R = 8 and two coarser.
DEFAULT_RESOLUTIONS = (4, 6, 8)
#: R_ref: 24 is a multiple of 3, 4, 6, 8 and 12, so no fine centre lies on a coarse cell edge.
DEFAULT_REFERENCE_RESOLUTION = 24
#: Simulation budget per setting [configurations]: the fast path (acquisition.study.fast_study) takes
#: well under a millisecond a sample, so 1500 keeps a setting around a second.
DEFAULT_MAX_SAMPLES = 1500
#: Resolutions a trade-off accepts (R = 1 has no interior to interpolate; above 64 the
#: simulation of even a symmetric campaign takes hours).
RESOLUTION_RANGE = (2, 64)

SYMMETRY_CHOICES = ("both", "declared", "none")


@dataclass(frozen=True)
class TradeoffRow:
    """One setting of the study.

    Attributes
    ----------
    resolution : int
        R of the campaign grid.
    symmetry : str
        "isotropic+reciprocal", "isotropic", "reciprocal" or "none".
    configurations : int
        Configurations planned (after symmetry reduction and reachability).
    hours : float
        Planned hardware time [h].
    simulated : bool
        Whether the setting was simulated (False: over the sample budget).
    samples : int
        Valid BRDF samples of the simulated run (0 if not simulated).
    simulated_hours : float
        Hardware time of the simulated run [h] (NaN if not simulated).
    error, cell_error : float
        See the module notes (NaN if not simulated): on the validation set, at the cells.
    coverage : float
        Weighted fraction of the validation set with an estimate (NaN if not simulated).
    wall_s : float
        Wall time of the simulation and evaluation [s].
    note : str
    reference_error : float
        The same metric on the reference grid's cell-centre pairs (module notes; NaN if not
        simulated).
    design : str
        "uniform" (the [grid] at R = ``resolution``), "half-diff" (θh = θd = φd steps =
        ``resolution``; :mod:`acquisition.designs`) or "adaptive" (``budget_h`` its budget;
        ``resolution`` 0).
    scan : str
        "stop-and-go" or "fly" (the design's configurations swept along paths:
        :mod:`acquisition.scans.fly`).
    scattered_error, scattered_coverage : float
        The validation-set error and coverage of the reconstruction from the scattered samples
        themselves (:class:`processing.scattered.ScatteredBRDF`, a fitted prior): the one
        reconstruction every design and scan has (module notes).
    error_estimate : float
        What the data say of that error without the truth: the reconstruction's cos²θi-weighted
        leave-one-out estimate (NaN if not simulated).
    budget_h : float
        An adaptive design's budget [h] (NaN for the others).
    failed : str
        Why the setting could not be studied, in one line ("" when it was): the other
        settings' rows are kept, and the table, the figure and the JSON hold the finished
        ones (:func:`finished`) with a line for each failed one.
    failed_on_input : bool
        Whether that was a ValueError — the setting asks for what cannot be (a budget below
        the pilot, a design the rig leaves empty) — rather than a failure while studying it.
    """

    resolution: int
    symmetry: str
    configurations: int
    hours: float
    simulated: bool
    samples: int = 0
    simulated_hours: float = math.nan
    error: float = math.nan
    cell_error: float = math.nan
    coverage: float = math.nan
    wall_s: float = 0.0
    note: str = ""
    reference_error: float = math.nan
    design: str = "uniform"
    scan: str = "stop-and-go"
    scattered_error: float = math.nan
    scattered_coverage: float = math.nan
    error_estimate: float = math.nan
    budget_h: float = math.nan
    failed: str = ""
    failed_on_input: bool = False


def _what(design: str, value, scan: str) -> str:
    """A setting's design as the progress lines name it: "R = 4", "half-diff 8 steps, fly scan", …"""
    return DESIGNS[design].study_label(value) + SCAN_MODES[scan].study_suffix


def setting_value(row: TradeoffRow) -> float:
    """The row's setting: its design's trade-off value (R, steps, a count or a budget)."""
    return float(getattr(row, DESIGNS[row.design].STUDY_VALUE))


def setting_label(row: TradeoffRow) -> str:
    """The setting a row is of: "R = 4, symmetry none", "adaptive, budget 1 h, symmetry …", …"""
    return f"{_what(row.design, setting_value(row), row.scan)}, symmetry {row.symmetry}"


def _row_value(design: str, value: float) -> dict:
    """The TradeoffRow fields of a setting's value (``resolution`` 0 with a budget)."""
    if DESIGNS[design].STUDY_VALUE == "budget_h":
        return {"resolution": 0, "budget_h": float(value)}
    return {"resolution": int(value), "budget_h": math.nan}


def _failed_row(design: str, value, iso: bool, rec: bool, scan: str, exc: Exception) -> TradeoffRow:
    """The row of a setting that failed with ``exc`` (its error in one line)."""
    message = " ".join(str(exc).split()) or type(exc).__name__
    if not isinstance(exc, ValueError):
        message = f"{type(exc).__name__}: {message}"
    v = _row_value(design, value)
    return TradeoffRow(v["resolution"], _symmetry_name(iso, rec), 0, math.nan, False, design=design, scan=scan,
                       budget_h=v["budget_h"], note="failed", failed=message,
                       failed_on_input=isinstance(exc, ValueError))


def finished(rows: Sequence[TradeoffRow]) -> list[TradeoffRow]:
    """The rows of the settings that did not fail (planned-only ones included)."""
    return [r for r in rows if not r.failed]


def parse_resolutions(text: str, option: str = "--resolutions") -> tuple[int, ...]:
    """"4,6,8,12" -> (4, 6, 8, 12), sorted and unique; ValueError naming ``option`` and what was wrong."""
    parts = [p.strip() for p in str(text).split(",")]
    if not parts or any(not p for p in parts):
        raise ValueError(f"{option} {text!r}: expected comma-separated integers such as 4,6,8,12")
    out = []
    for p in parts:
        try:
            r = int(p)
        except ValueError:
            raise ValueError(f"{option} {text!r}: {p!r} is not an integer; expected comma-separated "
                             "integers such as 4,6,8,12") from None
        if not RESOLUTION_RANGE[0] <= r <= RESOLUTION_RANGE[1]:
            raise ValueError(f"{option} {text!r}: {r} is outside [{RESOLUTION_RANGE[0]}, {RESOLUTION_RANGE[1]}]")
        out.append(r)
    return tuple(sorted(set(out)))


def parse_half_diff_steps(text: str, *, reciprocal: bool = False) -> tuple[int, ...]:
    """``--half-diff-steps`` "4,6,8,12" -> (4, 6, 8, 12): each the θh = θd = φd step count of a
    half-diff design; even with a reciprocal campaign (reciprocity pairs φd with φd + 180°)."""
    steps = parse_resolutions(text, "--half-diff-steps")
    odd = [n for n in steps if n % 2]
    if reciprocal and odd:
        raise ValueError(f"--half-diff-steps {text!r}: {odd[0]} is odd; the campaign is reciprocal, so φd steps "
                         "must be even (reciprocity pairs φd with φd + 180°)")
    return steps


#: Budgets an adaptive trade-off accepts [h].
BUDGET_RANGE_H = (0.01, 100.0)


def parse_budgets(text: str, option: str = "--adaptive-budgets") -> tuple[float, ...]:
    """"0.25,0.5,1" -> (0.25, 0.5, 1.0), sorted and unique; ValueError naming ``option``."""
    parts = [p.strip() for p in str(text).split(",")]
    out = []
    for p in parts:
        try:
            b = float(p)
        except ValueError:
            raise ValueError(f"{option} {text!r}: {p!r} is not a number of hours; expected e.g. 0.25,0.5,1") from None
        if not (math.isfinite(b) and BUDGET_RANGE_H[0] <= b <= BUDGET_RANGE_H[1]):
            raise ValueError(f"{option} {text!r}: {p} h is outside [{BUDGET_RANGE_H[0]:g}, {BUDGET_RANGE_H[1]:g}] h")
        out.append(b)
    return tuple(sorted(set(out)))


def parse_counts(text: str, option: str = "--random-counts") -> tuple[int, ...]:
    """"500,2000" -> (500, 2000), sorted and unique: configuration counts of the random
    design; ValueError naming ``option``."""
    from acquisition.designs.random_uniform import MAX_COUNT

    out = []
    for p in (p.strip() for p in str(text).split(",")):
        try:
            n = int(p)
        except ValueError:
            raise ValueError(f"{option} {text!r}: {p!r} is not an integer; expected counts such as 500,2000") from None
        if not 1 <= n <= MAX_COUNT:
            raise ValueError(f"{option} {text!r}: {n} is outside [1, {MAX_COUNT:,}]")
        out.append(n)
    return tuple(sorted(set(out)))


def _symmetry_name(isotropic: bool, reciprocal: bool) -> str:
    return "+".join(n for n, on in (("isotropic", isotropic), ("reciprocal", reciprocal)) if on) or "none"


def _variants(campaign: Campaign, which: str) -> list[tuple[bool, bool]]:
    if which not in SYMMETRY_CHOICES:
        raise ValueError(f"--symmetry {which!r}: expected one of {', '.join(SYMMETRY_CHOICES)}")
    declared = (campaign.isotropic, campaign.reciprocal)
    out = {"both": [declared, (False, False)], "declared": [declared], "none": [(False, False)]}[which]
    if which == "both" and declared == (False, False):
        log.info("the campaign declares no symmetry: one variant (none) per resolution")
    return list(dict.fromkeys(out))


def _toml_str(s: str) -> str:
    return json.dumps(s, ensure_ascii=False)  # JSON string escapes are valid TOML basic-string escapes


def _setting_campaign(campaign: Campaign, design: str, value: float, isotropic: bool, reciprocal: bool) -> Campaign:
    """The campaign of a setting: the design at ``value`` (its :meth:`study_variant`), with the
    given symmetry, with its own TOML text: the journal keeps the text, and
    :func:`~acquisition.reduction.reduce.load_samples` reads grid, symmetry and the white
    reflectance back from it."""
    sym = _symmetry_name(isotropic, reciprocal)
    v = DESIGNS[design].study_variant(value, isotropic, sym)
    c = campaign
    text = "\n".join([
        "[campaign]", f"name = {_toml_str(f'{c.name}-tradeoff-{v.tag}')}", f"sample = {_toml_str(c.sample)}",
        f"seed = {c.seed}", "",
        *(["[design]", *v.design, ""] if v.design else []),
        "[grid]", *v.grid, f"max_zenith_deg = {c.grid.max_zenith_deg!r}", "",
        "[symmetry]", f"isotropic = {str(isotropic).lower()}", f"reciprocal = {str(reciprocal).lower()}", "",
        "[capture]", f"exposures_s = {list(c.exposures_s)!r}", f"repeats = {c.repeats}", "",
        "[reference]", f"dark_every = {c.dark_every}", f"white_every_s = {c.white_every_s!r}",
        f"white_reflectance = {c.white_reflectance!r}", f"white_config_deg = {list(c.white_config_deg)!r}", ""])
    return parse_campaign(tomllib.loads(text), f"{campaign.path} (tradeoff {v.where})", text)


def tradeoff_study(campaign: Campaign, rig: RigConfig, resolutions: Sequence[int] = DEFAULT_RESOLUTIONS, *,
                   symmetry: str = "both", reference_resolution: int = DEFAULT_REFERENCE_RESOLUTION,
                   max_samples: int = DEFAULT_MAX_SAMPLES, progress: Callable[[str], None] | None = None,
                   workdir: str | Path | None = None, validation: int = DEFAULT_VALIDATION_PAIRS,
                   half_diff_steps: Sequence[int] = (), adaptive_budgets_h: Sequence[float] = (),
                   random_counts: Sequence[int] = (), fly: bool = False,
                   scattered: bool = True) -> list[TradeoffRow]:
    """Plan, simulate and score the campaign at each resolution and symmetry setting, and
    the half-diff design at each step count.

    Parameters
    ----------
    campaign : Campaign
        With a resolution grid (its resolution is replaced; everything else is kept).
    rig : RigConfig
        The simulated bench; its ``[sample]`` is the truth.
    resolutions : sequence of int
        R values, each in [2, 64].
    symmetry : {"both", "declared", "none"}
        The campaign's declared symmetry reduction and/or none.
    reference_resolution : int
        R_ref of the fine reference grid of ``reference_error`` (module notes).
    max_samples : int
        Settings with more planned configurations are not simulated.
    progress : callable(str), optional
        Receives one line per setting before and after its simulation.
    workdir : path-like, optional
        Where the temporary campaign folders go, for rigs the fast path does not cover
        (default: the system's temporary directory).
    validation : int
        M, the validation set's pairs (module notes).
    half_diff_steps : sequence of int
        Step counts N of half-diff designs (θh = θd = φd = N; φh = N too for an anisotropic
        campaign), each with the campaign's declared symmetry; its samples are binned into
        the half-diff matrix at R = N and interpolated in (ωh, ωd) (:func:`matrix_lookup`).
    adaptive_budgets_h : sequence of float
        Budgets [h] of the adaptive design (``[design] kind = "adaptive"``,
        :mod:`acquisition.designs.adaptive_stages`), each decided stage by stage from its own simulated data
        (:func:`acquisition.designs.adaptive_stages.adaptive_study`) with the campaign's declared symmetry.
    random_counts : sequence of int
        Configuration counts of the random design (``[design] kind = "random"``,
        :mod:`acquisition.designs.random_uniform`: ωi and ωo uniform in solid angle, the
        Monte-Carlo baseline), each with the campaign's declared symmetry.
    fly : bool
        Also each setting as a fly scan (:mod:`acquisition.scans.fly`: its configurations swept
        along paths while the detector streams; the adaptive design's stages as sweeps,
        :mod:`acquisition.designs.adaptive_fly`), simulated by the fly runner.
    scattered : bool
        Score the reconstruction from the scattered samples too (``scattered_error``).

    Returns
    -------
    list of TradeoffRow
        One per (resolution, symmetry), by symmetry variant then resolution (design
        "uniform"); then one per half-diff step count, adaptive budget and random count; then,
        with ``fly``, each of them flown. A setting that
        fails does not end the study: its row says why (``failed``) and the others go on.
    """
    from acquisition.planner import make_plan
    from acquisition.study.fast_study import UnsupportedStudy, simulate_plan
    from simulator.sample import sample_from_table

    if campaign.grid.explicit:
        raise ValueError(f"{campaign.path}: the trade-off varies the grid resolution; the campaign lists explicit "
                         "angles instead of [grid] resolution")
    if not resolutions and not half_diff_steps and not adaptive_budgets_h and not random_counts:
        raise ValueError("tradeoff: nothing to study; expected resolutions (e.g. 4,6,8), half-diff steps, "
                         "adaptive budgets or random counts")
    bad = [r for r in resolutions if not RESOLUTION_RANGE[0] <= int(r) <= RESOLUTION_RANGE[1]]
    if bad:
        raise ValueError(f"tradeoff: resolutions {bad} are outside [{RESOLUTION_RANGE[0]}, {RESOLUTION_RANGE[1]}]")
    bad = [r for r in half_diff_steps if not RESOLUTION_RANGE[0] <= int(r) <= RESOLUTION_RANGE[1]
           or (campaign.reciprocal and int(r) % 2)]
    if bad:
        odd = " or odd (the campaign is reciprocal: φd steps must be even)" if campaign.reciprocal else ""
        raise ValueError(f"tradeoff: half-diff steps {bad} are outside "
                         f"[{RESOLUTION_RANGE[0]}, {RESOLUTION_RANGE[1]}]{odd}")
    if not isinstance(max_samples, int) or max_samples < 1:
        raise ValueError(f"--max-samples {max_samples!r}: expected an integer >= 1")
    if resolutions and reference_resolution <= max(resolutions):
        log.info("reference grid R_ref = %d is not finer than R = %d: its error column says little there; the "
                 "validation set's does", reference_resolution, max(resolutions))
    say = progress or (lambda line: None)
    zmax = campaign.grid.max_zenith_deg
    truth = sample_from_table(rig.sample, rig.path).model
    truth_ref = truth_table(truth, reference_resolution, zmax)
    wi_val, wo_val = validation_pairs(zmax, validation)
    truth_val = truth_at(truth, wi_val, wo_val)
    # (design, its value, isotropic, reciprocal, scan): the uniform grid in each symmetry variant,
    # the other designs in the campaign's declared symmetry
    values: dict[str, list[float]] = {"uniform": sorted(set(resolutions)), "half-diff": sorted(set(half_diff_steps)),
              "adaptive": sorted(set(adaptive_budgets_h)), "random": sorted(set(random_counts))}
    settings: list[tuple[str, float, bool, bool, str]] = [
        ("uniform", int(R), iso, rec, "stop-and-go")
        for iso, rec in _variants(campaign, symmetry) for R in values["uniform"]]
    settings += [(design, v, campaign.isotropic, campaign.reciprocal, "stop-and-go")
                 for design in ("half-diff", "adaptive", "random") for v in values[design]]
    if fly:
        settings += [(*st[:4], "fly") for st in settings]
    val = (wi_val, wo_val, truth_val)

    def study_setting(n: int, design: str, R, iso: bool, rec: bool, scan: str, tmp: str) -> TradeoffRow:
        """One setting planned, simulated and scored (its row)."""
        sym = _symmetry_name(iso, rec)
        what = _what(design, R, scan)
        t0 = time.perf_counter()
        c = _scan_campaign(_setting_campaign(campaign, design, R, iso, rec), scan)
        method = method_for(c)
        folder = Path(tmp) / f"{design}{R:g}-{sym}-{scan}"
        own = None
        if method.policy is not None:  # stages decided from the data
            say(f"[{n}/{len(settings)}] {what}, symmetry {sym}: deciding and simulating its stages")
            study = method.policy.study(c, rig) if method.scan.fast else None
            if study is None:  # simulated by the runner itself
                from acquisition.study.simulated_runs import staged_study

                study = staged_study(c, rig, folder)
            s, hours, configurations = study.run, study.hours, len(study.run.phi_i)
            hardware_s = s.hardware_s
            # the design's own reconstruction (lobe-warped, its fitted prior) and estimate
            own = (study.brdf, (study.estimate or {}).get("regions"))
        else:
            plan = make_plan(c, rig)
            n_design = len(plan)  # the budget counts the design's configurations
            scan_plan = method.scan.prepare(c, rig, plan)
            configurations, estimate = method.scan.measurements(scan_plan), method.scan.estimate(scan_plan)
            hours = estimate["total_s"] / 3600.0
            head = (f"[{n}/{len(settings)}] {what}, symmetry {sym}: {configurations:,} configurations, "
                    f"{hours:.3g} h planned")
            if n_design > max_samples:
                note = f"planned only: {n_design:,} configurations exceed the simulation budget of {max_samples:,}"
                say(f"{head}; {note}")
                log.info("%s; %s", head, note)
                return TradeoffRow(configurations=configurations, hours=hours, simulated=False, symmetry=sym, note=note,
                                   design=design, scan=scan, **_row_value(design, R))
            say(f"{head}; simulating")
            if method.scan.fast:
                s, hardware_s = _simulate(plan, c, rig, folder, simulate_plan, UnsupportedStudy)
            else:  # one journal transaction per segment: the runner itself, on the stop-and-go plan
                from acquisition.study.simulated_runs import simulated_run

                s, hardware_s = simulated_run(c, rig, folder, plan)
        row = _score(s, design, R, sym, configurations, hours, hardware_s, method, zmax, val, truth, truth_ref,
                     reference_resolution, scattered, own)
        row = replace(row, wall_s=time.perf_counter() - t0)
        line = (f"    error on the validation set {_pct(row.error)} bilinear in the matrix, "
                f"{_pct(row.scattered_error)} reconstructed from the samples "
                f"(estimated from the data: {_pct(row.error_estimate)}); "
                f"{_pct(row.reference_error)} on the reference grid, {_pct(row.cell_error)} at the cells; "
                f"{row.samples:,} samples; {row.wall_s:.1f} s")
        say(line)
        log.info("%s: %s", what, line.strip())
        return row

    rows = []
    with tempfile.TemporaryDirectory(prefix="gonio-tradeoff-", dir=workdir) as tmp:
        for n, (design, R, iso, rec, scan) in enumerate(settings, 1):
            try:
                rows.append(study_setting(n, design, R, iso, rec, scan, tmp))
            except Exception as exc:  # the other settings' rows are kept: the study says which failed and why
                rows.append(_failed_row(design, R, iso, rec, scan, exc))
                say(f"[{n}/{len(settings)}] {setting_label(rows[-1])}: failed: {rows[-1].failed}")
                log.debug("trade-off setting %s failed", setting_label(rows[-1]), exc_info=True)
    return rows


def _scan_campaign(campaign: Campaign, mode: str) -> Campaign:
    """The campaign with ``[scan] mode`` (a fly scan at its default speed: ``max_smear_deg``)."""
    text = campaign.text.rstrip("\n") + f'\n\n[scan]\nmode = "{mode}"\n'
    return parse_campaign(tomllib.loads(text), f"{campaign.path} ({mode})", text)


def _pct(x: float) -> str:
    return f"{100 * x:.3g} %" if math.isfinite(x) else "n/a"


def _score(s, design: str, value: float, sym: str, configurations: int, hours: float, hardware_s: float,
           method: Method, zmax: float, val, truth, truth_ref, reference_resolution: int, scattered: bool,
           own=None) -> TradeoffRow:
    """A simulated setting's row: the matrix errors (designs whose configurations are a matrix's
    cells: ``OWN_MATRIX``, the uniform and half-diff ones) and the scattered reconstruction's
    (every design; ``own`` = (brdf, estimate): a design's own reconstruction and error
    estimate, the adaptive design's lobe-warped one, in place of :func:`scattered_reconstruction`)."""
    wi_val, wo_val, truth_val = val
    ok = s.brdf.valid
    err = cov = ref_err = cerr = math.nan
    note = ""
    par = DESIGNS[design].OWN_MATRIX
    R = int(value)
    if par is not None:
        m = BRDFMatrix.from_samples(R, s.phi_i[ok], s.theta_i[ok], s.phi_o[ok], s.theta_o[ok], s.brdf.f_r[ok],
                                    variances=s.brdf.sigma[ok] ** 2, isotropic=s.isotropic, reciprocal=s.reciprocal,
                                    max_zenith_deg=zmax, **({"parametrization": par} if par != "standard" else {}))
        err, cov = validation_error(matrix_lookup(m, wi_val, wo_val), truth_val, wi_val)
        ref_err, _ = reconstruction_error(m, truth_ref, reference_resolution)
        cerr = cell_error(m, truth_table(truth, R, zmax, par))
        missing = m.fraction(CellState.MISSING)
        note = f"{missing:.0%} of the cells missing" if missing else ""
    s_err = s_cov = estimate = math.nan
    if own is not None and own[0] is not None:
        rec = own[0]
        s_err, s_cov = validation_error(rec.eval(wi_val, wo_val), truth_val, wi_val)
        estimate = float(own[1]) if own[1] is not None else float(rec.error_estimate())
    elif scattered:
        rec = scattered_reconstruction(s, zmax, groups=method.scan.groups(s))
        s_err, s_cov = validation_error(rec.eval(wi_val, wo_val), truth_val, wi_val)
        estimate = float(rec.error_estimate())
    v = _row_value(design, value)
    return TradeoffRow(v["resolution"], sym, configurations, hours, True, int(ok.sum()), hardware_s / 3600.0, err, cerr,
                       cov, 0.0, note, ref_err, design, method.scan.mode, s_err, s_cov, estimate, v["budget_h"])


def scattered_reconstruction(s, max_zenith_deg: float, *, groups=None):
    """The BRDF reconstructed from a simulated run's valid samples (module notes); ``groups``
    (a fly scan's paths, :meth:`acquisition.methods.ScanMode.groups`): its leave-one-out
    estimate leaves whole sweeps out — a reading's neighbours on its own path would predict it
    too well."""
    from processing.scattered import ScatteredBRDF

    ok = s.brdf.valid
    return ScatteredBRDF.from_samples(s.phi_i[ok], s.theta_i[ok], s.phi_o[ok], s.theta_o[ok], s.brdf.f_r[ok],
                                      isotropic=s.isotropic, reciprocal=s.reciprocal, prior="fit",
                                      max_zenith_deg=max_zenith_deg, groups=None if groups is None else groups[ok])


def _simulate(plan, campaign: Campaign, rig: RigConfig, folder: Path, simulate_plan, unsupported):
    """(samples, hardware seconds) of the plan simulated: the fast path, or — for what only
    the runner simulates — a simulated run into ``folder`` reduced by load_samples."""
    from acquisition.study.simulated_runs import simulated_run

    try:
        run = simulate_plan(plan, rig=rig)
        return run, run.hardware_s
    except unsupported as exc:
        log.info("%s; simulating through the runner", exc)
    return simulated_run(campaign, rig, folder, plan)
