"""The adaptive sampling design: a pilot, a fit of it, lobe-warped placements, then
refinement where the data's own error estimate is largest, within a budget of planned hours.

``[design] kind = "adaptive"`` (:class:`acquisition.designs.adaptive.AdaptiveDesign` holds its keys and plans its pilot)
measures in **stages**, each planned by the one planner (:func:`acquisition.planner.make_plan`
with the stage's configurations: symmetry classes, feasibility per reason, motion order and
the estimate, whose ``total_s`` is the stage's planned seconds):

1. **pilot** (decided without data): the retro-reflection line and the specular plane at
   ``pilot_steps`` zeniths t_k from 0 to the zenith limit (the campaign's and the rig's,
   whichever is lower). The detector cannot sit on the light, so the retro line is measured
   ``min_separation_deg`` + :data:`RETRO_MARGIN_DEG` beside it, in the plane (θo = θi + that,
   or θi − that where θi + that is beyond the limit; φo = φi); the specular plane is the
   t_k × t_k grid at φo = φi + 180° (with reciprocity the planner measures one of each
   (θi, θo), (θo, θi) pair; θi = θo = 0 there is the light's own direction, left out as
   occlusion). Isotropic: φi = 0; anisotropic: ``pilot_azimuths`` φi over [0°, 180°).
2. **fit**: a one-channel Cook–Torrance (:func:`processing.fit.fit_cook_torrance`,
   "solid-angle" weighting) to every valid sample so far (at most :data:`FIT_MAX_SAMPLES`,
   taken evenly); a fit that fails or returns non-finite parameters is logged and the stage
   goes on without a lobe (the warp falls back to MERL's √θh, the reconstruction to no prior).
3. **warped** (the stage after the pilot, ``first_stage_fraction`` of the budget):
   half/difference configurations from a scrambled Halton sequence (seeded by the campaign's
   seed and the stage number) whose θh are quantiles of the density mixing the fitted lobe's
   normal distribution D(θh) cos θh sin θh (weight ``lobe_weight``) with a floor uniform in
   √θh; θd uniform in [0°, 90°], φd uniform in [0°, 180°) with reciprocity (it maps φd to
   φd + 180°) or [0°, 360°), φh uniform too for an anisotropic sample. The mixture's CDF is
   the *warp* u(θh) (:class:`LobeWarp`). Candidates are taken in sequence order until the
   stage's share of the budget is bought; the structurally empty ones among them are left
   out as ``below-horizon`` / ``beyond-zenith-limit`` and the infeasible by the rig's reasons.
   A stage's placements reach the planner in a greedy nearest-neighbour tour of the rig's
   motion time (:func:`_tour`), one of the orders it compares: quasi-random placements share
   no joint values, so its serpentines over distinct values do little for them (the tour
   about halves the planned time per configuration on the demo rig).
4. **refine** (``stage_fraction`` of the budget each, the last one taking what is left):
   the samples so far are reconstructed (:class:`processing.scattered.ScatteredBRDF`, warp
   from the lobe, the fitted Cook–Torrance as the prior of a ratio), and their leave-one-out
   residuals r_j are aggregated over the **regions** — cells of a coarse grid in (u, θd, φd)
   (:data:`REGION_STEPS`; and φh for anisotropic samples) — into an estimate of each
   region's share of the validation error: E_c = Ω_c · mean_c(cos²θi · max(r² − σ², 0)),
   with Ω_c the region's measure in dωi dωo (the validation pairs are uniform in it) and σ
   the samples' own standard uncertainty from their repeats (a LOO residual carries the
   sample's noise, which more samples would not remove). The global estimate is
   √(Σ E_c / Σ F_c), F_c = Ω_c · mean_c(cos²θi f²) — :func:`region_estimate`. New samples go
   to the regions by water-filling: a region of error mass E_c with n_c samples is brought to
   n_c + a_c minimizing Σ E_c (n_c / (n_c + a_c))^γ (γ = 4/d, the bias of a local linear
   fit in d dimensions), placed at quasi-random points of the region (Halton, seeded by the
   stage number).
5. Stages go on until the planned hours of all of them reach ``budget_h`` (a remainder below
   :data:`MIN_STAGE_FRACTION` of a refinement stage, or one that would buy fewer than
   :data:`MIN_STAGE_CONFIGURATIONS`, is not spent), or the estimate reaches ``target_error``.
   A budget below the pilot's planned time is refused (``design.budget_h``).

Every decision is :func:`next_stage` — a pure function of the measured samples, the
campaign, the rig and the stages so far — shared by the runner (:mod:`acquisition.run.staged`
with the policy :data:`ADAPTIVE_STAGES`, whose journal records each stage before it runs) and
the study (:func:`adaptive_study`). Its
inputs never include the simulator's truth. Within one software and BLAS configuration it is
reproducible bit for bit; the fit and the regions' error masses enter the placements rounded
to :data:`acquisition.designs.adaptive_model.DECISION_DIGITS` significant digits, so that a resume on
a machine that rounds differently (e.g. another BLAS thread count) decides the same unless a
value lies on a rounding edge. The fit, the warp, the reconstruction and the
regions live in :mod:`acquisition.designs.adaptive_model`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from acquisition.designs.adaptive import RETRO_MARGIN_DEG, pilot_configurations
from acquisition.designs.adaptive_model import (
    FIT_MAX_SAMPLES,
    REGION_PHI_H,
    REGION_STEPS,
    LobeWarp,
    RegionEstimate,
    allocate,
    fit_lobe,
    from_unit,
    lobe_warp,
    reconstruct,
    region_estimate,
    round_significant,
    structural_codes,
    valid_samples,
)
from acquisition.designs.base import StagePolicy

log = logging.getLogger(__name__)

__all__ = ["Stage", "LobeWarp", "RegionEstimate", "pilot_configurations", "pilot_stage", "next_stage", "fit_lobe",
           "lobe_warp", "reconstruct", "region_estimate", "assess", "build_plan", "adaptive_study", "AdaptiveStudy",
           "ADAPTIVE_STAGES", "RETRO_MARGIN_DEG", "REGION_STEPS", "MIN_STAGE_FRACTION", "MIN_STAGE_CONFIGURATIONS",
           "FIT_MAX_SAMPLES", "REGION_PHI_H"]

#: A remainder of the budget below this fraction of a refinement stage is not spent.
MIN_STAGE_FRACTION = 0.25
#: A stage of fewer configurations is not worth its references (and its park): not made.
MIN_STAGE_CONFIGURATIONS = 8
#: Budget iterations of a stage: its size rescaled to the planned seconds.
_SIZE_ITERATIONS = 4


# -- stages --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Stage:
    """One stage of an adaptive campaign: what it measures and why (its journal record).

    ``phi_i`` … ``theta_o`` [deg] are the configurations measured, in plan order, and
    ``grid_index`` their indices, unique over the campaign: ``index_base`` + the position in
    the stage's candidate list (``candidates`` long, the infeasible and structurally empty
    ones counted in ``left_out``). ``planned_s`` is the planner's estimate of the stage,
    ``estimate`` all of it. ``fit`` is the Cook–Torrance fitted to the samples before the
    stage (None: the pilot, or a failed fit), ``error`` the data's error estimate that led to
    it (``{"loo": …, "regions": …}``; None for the pilot).
    """

    number: int
    kind: str  # "pilot", "warped" or "refine"
    phi_i: tuple[float, ...]
    theta_i: tuple[float, ...]
    phi_o: tuple[float, ...]
    theta_o: tuple[float, ...]
    grid_index: tuple[int, ...]
    index_base: int
    candidates: int
    left_out: dict = field(default_factory=dict)
    planned_s: float = 0.0
    estimate: dict = field(default_factory=dict)
    fit: dict | None = None
    error: dict | None = None
    note: str = ""

    def __len__(self) -> int:
        return len(self.phi_i)

    def to_record(self) -> dict:
        """The JSON-able record (floats round-trip exactly through ``json``)."""
        return {"stage": self.number, "kind": self.kind, "phi_i_deg": list(self.phi_i),
                "theta_i_deg": list(self.theta_i), "phi_o_deg": list(self.phi_o), "theta_o_deg": list(self.theta_o),
                "config_index": list(self.grid_index), "index_base": self.index_base, "candidates": self.candidates,
                "left_out": dict(self.left_out), "planned_s": self.planned_s, "estimate": dict(self.estimate),
                "fit": self.fit, "error_estimate": self.error, "note": self.note}

    @classmethod
    def from_record(cls, r: dict) -> "Stage":
        return cls(int(r["stage"]), str(r["kind"]), tuple(float(v) for v in r["phi_i_deg"]),
                   tuple(float(v) for v in r["theta_i_deg"]), tuple(float(v) for v in r["phi_o_deg"]),
                   tuple(float(v) for v in r["theta_o_deg"]), tuple(int(v) for v in r["config_index"]),
                   int(r["index_base"]), int(r["candidates"]), dict(r["left_out"]), float(r["planned_s"]),
                   dict(r["estimate"]), r["fit"], r["error_estimate"], str(r.get("note", "")))


def _stage_from_plan(plan, number: int, kind: str, base: int, fit, error, note: str = "") -> Stage:
    idx = tuple(int(base + g) for g in plan.grid_index)
    return Stage(number, kind, tuple(float(v) for v in plan.phi_i), tuple(float(v) for v in plan.theta_i),
                 tuple(float(v) for v in plan.phi_o), tuple(float(v) for v in plan.theta_o), idx, base,
                 int(plan.full_grid), {k: int(v) for k, v in plan.left_out.items()}, float(plan.estimate["total_s"]),
                 {k: float(v) for k, v in plan.estimate.items()}, fit, error, note)


def pilot_stage(campaign, rig) -> Stage:
    """Stage 0: the pilot, planned (module notes); an empty one is refused."""
    from acquisition.planner import check_something_to_measure, make_plan

    plan = make_plan(campaign, rig, configurations=pilot_configurations(campaign, rig))
    check_something_to_measure(plan)  # no pilot: nothing to decide the later stages from
    d = campaign.design
    if plan.estimate["total_s"] > d.budget_h * 3600.0:
        raise ValueError(f"{campaign.path}: design.budget_h: {d.budget_h:g} h is less than the pilot alone "
                         f"({plan.estimate['total_s'] / 3600.0:.3g} h planned with pilot_steps = {d.pilot_steps}); "
                         "raise budget_h or lower pilot_steps")
    return _stage_from_plan(plan, 0, "pilot", 0, None, None, "retro-reflection line and specular plane")


def build_plan(campaign, rig, stages):
    """The campaign's growing plan: the stages' configurations concatenated in stage order,
    each stage in its own plan order, with the journal's unique indices (:class:`Stage`);
    joints from :func:`acquisition.planner.plan_configurations` of the recorded angles, so a
    plan rebuilt from the journal's records is the plan that ran."""
    from acquisition.planner import Plan, plan_configurations

    parts = []
    for s in stages:
        if not len(s):
            continue
        p = plan_configurations(campaign, rig, s.phi_i, s.theta_i, s.phi_o, s.theta_o, reorder=False)
        if len(p) != len(s):
            raise ValueError(f"{campaign.path}: adaptive stage {s.number} repeats a configuration; "
                             "its record is corrupt")
        parts.append(p)
    names = list(parts[0].joints) if parts else []

    def cat(key):
        return np.concatenate([getattr(p, key) for p in parts]) if parts else np.zeros(0)

    left_out: dict[str, int] = {}
    for s in stages:
        for k, v in s.left_out.items():
            left_out[k] = left_out.get(k, 0) + int(v)
    estimate: dict[str, float] = {}
    for s in stages:
        for k, v in s.estimate.items():
            estimate[k] = estimate.get(k, 0.0) + float(v)
    index = np.array([g for s in stages for g in s.grid_index], dtype=np.int64)
    return Plan(campaign, rig, cat("phi_i"), cat("theta_i"), cat("phi_o"), cat("theta_o"),
                {n: np.concatenate([p.joints[n] for p in parts]) for n in names}, index,
                int(sum(s.candidates for s in stages)), left_out, estimate)


# -- placements ------------------------------------------------------------------------------------
def _halton(d: int, n: int, seed: int) -> np.ndarray:
    from scipy.stats import qmc

    return qmc.Halton(d, scramble=True, seed=seed).random(n) if n > 0 else np.zeros((0, d))


def _seed(campaign, number: int) -> int:
    return int(campaign.seed) * 1009 + int(number)


def _candidates(campaign, rig, warp, x, group=None, wanted=None):
    """Configurations of unit-cube points x, cut so that each group (all one group: None)
    keeps its points up to its ``wanted``-th feasible one (infeasible ones before the cut
    stay, to be left out by their reasons)."""
    from acquisition.planner import classify_design

    th, ph, td, pd = from_unit(campaign, warp, x)
    p_i, t_i, p_o, t_o, code = structural_codes(campaign, th, ph, td, pd)
    reason, joints = classify_design(rig, p_i, t_i, p_o, t_o, code)
    feasible = reason == 0
    if group is None:
        group = np.zeros(len(x), dtype=np.int64)
        wanted = np.array([wanted])
    keep = np.zeros(len(x), dtype=bool)
    for g in np.unique(group):
        members = np.flatnonzero(group == g)
        rank = np.cumsum(feasible[members])
        need = int(wanted[g])
        if need <= 0:
            continue
        cut = np.searchsorted(rank, need) + 1  # members up to the need-th feasible one
        keep[members[:cut]] = True
    k = np.flatnonzero(keep)
    ok = k[feasible[k]]
    k = np.concatenate([ok[_tour(rig, {n: v[ok] for n, v in joints.items()})], k[~feasible[k]]])
    return p_i[k], t_i[k], p_o[k], t_o[k], code[k]


def _tour(rig, joints: dict) -> np.ndarray:
    """A greedy nearest-neighbour order of configurations in the rig's motion time (the
    slowest axis's trapezoid from where the arms stand, from the park position on), for the
    planner to compare with its own orders: quasi-random placements share no joint values,
    so its serpentines over distinct values do little for them."""
    from drivers.motion import trapezoid_time_s

    names = list(joints)
    n = len(joints[names[0]]) if names else 0
    if n < 3:
        return np.arange(n)
    q = np.stack([np.asarray(joints[k], dtype=np.float64) for k in names], axis=1)
    v = np.array([rig.axes[k].max_velocity_deg_s for k in names], dtype=np.float64)
    a = np.array([rig.axes[k].max_acceleration_deg_s2 for k in names], dtype=np.float64)
    here = np.array([rig.axes[k].park_deg for k in names], dtype=np.float64)
    left = np.ones(n, dtype=bool)
    order = np.empty(n, dtype=np.int64)
    for step in range(n):
        cost = trapezoid_time_s(q - here, v, a).max(axis=1)
        cost[~left] = np.inf
        j = int(np.argmin(cost))
        order[step] = j
        left[j] = False
        here = q[j]
    return order


def _dims(campaign) -> int:
    return 3 if campaign.isotropic else 4


def _warped_points(campaign, number: int, count: int) -> np.ndarray:
    return _halton(_dims(campaign), count, _seed(campaign, number))


def _refine_points(campaign, number: int, alloc: np.ndarray, shape, oversample: np.ndarray):
    """Unit-cube points in the regions with an allocation, ``oversample`` × as many as
    wanted (for the structurally empty part), and each one's region."""
    cells = np.flatnonzero(alloc > 0)
    counts = np.ceil(alloc[cells] * oversample[cells]).astype(np.int64) + 2
    q = _halton(len(shape), int(counts.sum()), _seed(campaign, number))
    group = np.repeat(cells, counts)
    lower = np.stack(np.unravel_index(group, shape), axis=1).astype(np.float64)
    x = (lower + q) / np.array(shape, dtype=np.float64)
    return x, group


def _plan_within(campaign, rig, share_s: float, per_config_s: float, make):
    """The stage's plan whose estimate fits ``share_s``: ``make(count)`` plans ``count``
    feasible placements; the count is rescaled by planned/share a few times (deterministic)."""
    count = max(1, int(share_s / max(per_config_s, 1e-3)))
    plan = make(count)
    for _ in range(_SIZE_ITERATIONS):
        total = plan.estimate["total_s"]
        if total <= share_s and total >= 0.95 * share_s:
            break
        new = max(1, int(count * share_s / max(total, 1e-9)))
        if total <= share_s and new <= count:
            break
        if new == count:
            new = count - 1 if total > share_s else count + 1
        count = new
        plan = make(count)
    while plan.estimate["total_s"] > share_s and count > 1:  # never over the share
        count = max(1, int(count * 0.97))
        plan = make(count)
    return plan


def budget_left(campaign, stages) -> tuple[float, float, float]:
    """(the budget, what the stages so far leave of it, a refinement stage's share) [s]."""
    d = campaign.design
    budget = d.budget_h * 3600.0
    return budget, budget - float(sum(s.planned_s for s in stages)), d.stage_fraction * budget


def next_stage(campaign, rig, samples, stages, final: dict | None = None) -> Stage | None:
    """The next stage, or None when the budget is spent or the target error reached.

    A pure function of the measured ``samples`` (an object with ``phi_i`` … ``theta_o``
    [deg] and ``brdf`` (``f_r``, ``sigma``, ``valid``): :class:`acquisition.reduction.reduce.CampaignSamples`
    or :class:`acquisition.study.fast_study.StudyRun`), the campaign, the rig and the ``stages`` so far
    (module notes) — the runner and the study call it alike, and a resumed run recomputes it
    identically. ``final``: filled with :func:`assess`'s result when the decision that no stage
    follows needed the reconstruction of all samples (the target reached), so it is not built
    again to record it.
    """
    from acquisition.planner import make_plan

    d = campaign.design
    budget, remaining, stage_s = budget_left(campaign, stages)
    if remaining < MIN_STAGE_FRACTION * stage_s:
        log.info("adaptive: %.0f s of the %.0f s budget left, less than a stage's %.0f %%: done", remaining, budget,
                 100 * MIN_STAGE_FRACTION)
        return None
    number = len(stages)
    fit = fit_lobe(samples)
    warp = lobe_warp(fit, d.lobe_weight)
    ok, _ = valid_samples(samples)
    error = None
    est = None
    if ok.sum() >= 2:
        recon = reconstruct(campaign, samples, fit, warp)
        est = region_estimate(campaign, samples, warp, recon)
        error = {"loo": est.loo, "regions": est.regions}
        log.info("adaptive: after stage %d, %d samples: error estimate %.3g (regions), %.3g (LOO)", number - 1,
                 int(ok.sum()), est.regions, est.loo)
        if d.target_error is not None and est.regions <= d.target_error:
            log.info("adaptive: the error estimate %.3g reached the target %.3g: done", est.regions, d.target_error)
            if final is not None:  # what assess would return: the same fit, reconstruction and estimate
                final.update(samples=int(ok.sum()), fit=fit, error_estimate=error, brdf=recon)
            return None
    kind = "warped" if number == 1 or est is None else "refine"
    share = d.first_stage_fraction * budget if kind == "warped" else stage_s
    share = min(share, remaining)
    if remaining - share < MIN_STAGE_FRACTION * stage_s:
        share = remaining  # the tail would not make a stage: spend it now
    last = stages[-1]
    per = last.planned_s / max(len(last), 1)
    base = max(s.index_base + s.candidates for s in stages)
    if kind == "warped":
        # enough candidates for the feasible fraction (about a half in half/difference space)
        def make(count):
            x = _warped_points(campaign, number, 4 * count + 64)
            cfg = _candidates(campaign, rig, warp, x, wanted=count)
            return make_plan(campaign, rig, configurations=cfg)

        note = f"lobe-warped placements ({warp!r})"
    else:
        assert est is not None  # "refine" only follows an error estimate
        shape = est.E.shape
        gamma = 4.0 / len(shape)
        # candidates for the structurally empty part of a region, and a margin for the rig's reasons
        oversample = 1.5 / np.maximum(est.valid.ravel(), 0.02)

        mass = round_significant(est.E)  # what the placements depend on, to DECISION_DIGITS

        def make(count):
            alloc = allocate(mass, est.n, count, gamma)
            x, group = _refine_points(campaign, number, alloc, shape, oversample)
            cfg = _candidates(campaign, rig, warp, x, group, alloc)
            return make_plan(campaign, rig, configurations=cfg)

        top = np.argsort(-est.E.ravel(), kind="stable")[:5]
        note = (f"refined where the error mass is largest (regions {[int(c) for c in top]} of {est.E.size}, "
                f"{est.E.ravel()[top].sum() / max(est.E.sum(), 1e-300):.0%} of it)")
    plan = _plan_within(campaign, rig, share, per, make)
    if len(plan) < MIN_STAGE_CONFIGURATIONS and share < remaining:  # its references ate the share: all that is left
        plan = _plan_within(campaign, rig, remaining, per, make)
    if len(plan) < MIN_STAGE_CONFIGURATIONS:
        log.info("adaptive: stage %d would measure %d configurations, not worth its references: done", number,
                 len(plan))
        return None
    return _stage_from_plan(plan, number, kind, base, fit, error, note)


def assess(campaign, samples, reconstruction=None) -> dict:
    """The reconstruction of all samples and the data's error estimate, as the next decision
    would see them: ``{"samples", "fit", "error_estimate": {"loo", "regions"}, "brdf"}``
    (``brdf`` the :class:`processing.scattered.ScatteredBRDF`; the rest JSON-able).
    ``reconstruction(campaign, samples, fit, warp)``: how the samples are reconstructed
    (default :func:`reconstruct`; fly scans leave whole paths out, ``reconstruct_grouped``)."""
    fit = fit_lobe(samples)
    warp = lobe_warp(fit, campaign.design.lobe_weight)
    ok, _ = valid_samples(samples)
    out = {"samples": int(ok.sum()), "fit": fit, "error_estimate": None, "brdf": None}
    if ok.sum() >= 2:
        recon = (reconstruction or reconstruct)(campaign, samples, fit, warp)
        est = region_estimate(campaign, samples, warp, recon)
        out.update(error_estimate={"loo": est.loo, "regions": est.regions}, brdf=recon)
    return out


# -- the study -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class AdaptiveStudy:
    """An adaptive campaign decided on the fast simulation path: the samples of the final
    plan (:class:`acquisition.study.fast_study.StudyRun`), the planned hours of all stages, the stages,
    and the final reconstruction (:func:`reconstruct` with the last fit)."""

    run: Any  # the samples: a StudyRun of the fast path, or a SimulatedRun of the runner
    hours: float
    stages: tuple
    brdf: object
    fit: dict | None
    #: The data's error estimate after the last stage ({"loo", "regions"}; None: too few samples).
    estimate: dict | None = None

    def __iter__(self):
        """``run, hours, stages = adaptive_study(...)``."""
        return iter((self.run, self.hours, self.stages))

    @property
    def configurations(self) -> int:
        """Configurations measured over all stages."""
        return int(sum(len(s) for s in self.stages))


def adaptive_study(campaign, rig) -> AdaptiveStudy:
    """The adaptive campaign's decisions on :func:`acquisition.study.fast_study.simulate_plan` runs.

    The same :func:`next_stage` as the runner's, on the readings of the growing plan
    simulated from the start at each decision (bit-for-bit what a simulated runner would
    journal for that plan). The one difference from a real (or ``--simulate``) run is the
    schedule of references at stage boundaries: the runner starts each stage after the
    previous one's closing white reference (so there is one more white per stage, and the
    first move of a stage starts from the white configuration), while the study simulates
    the concatenated plan in one pass, whites falling by the cadence only (and at the end).
    The readings therefore differ by the lamp drift between those whites, and so may, in
    principle, the decisions.
    """
    from acquisition.study.fast_study import simulate_plan

    stages = [pilot_stage(campaign, rig)]
    while True:
        run = simulate_plan(build_plan(campaign, rig, stages), rig=rig)
        nxt, final = _decide(campaign, rig, run, stages)  # the final assessment built once, as the run loop's
        if nxt is None:
            break
        stages.append(nxt)
    assert final is not None  # _decide's contract when no stage follows
    hours = sum(s.planned_s for s in stages) / 3600.0
    return AdaptiveStudy(run, hours, tuple(stages), final["brdf"], final["fit"], final["error_estimate"])


def _describe(stage: Stage, plan) -> str:
    return (f"adaptive stage {stage.number} ({stage.kind}): {len(stage)} configurations, {stage.planned_s:.0f} s "
            f"planned; {len(plan)} in the plan")


#: The adaptive design's stage policy, stop and go: the pilot, the growing plan, the next stage
#: from the data, the final assessment, the fast study. Journal records: ``adaptive_stage_NNN``
#: (:meth:`Stage.to_record`) and ``adaptive_final``.
def _decide(campaign, rig, samples, stages) -> tuple[Stage | None, dict | None]:
    final: dict = {}
    stage = next_stage(campaign, rig, samples, stages, final)  # looked up when called: tests may replace it
    return (stage, None) if stage is not None else (None, final or assess(campaign, samples))


ADAPTIVE_STAGES = StagePolicy("adaptive_stage_{:03d}", "adaptive_final", pilot_stage, Stage.from_record, build_plan,
                              _decide, lambda c, samples: assess(c, samples), adaptive_study, _describe)
