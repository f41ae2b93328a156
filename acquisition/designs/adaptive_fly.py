"""The adaptive design flown: stages of detector sweeps, a velocity profile from the fitted
lobe, refinement by sweep planes where the path-out error estimate is largest.

``[design] kind = "adaptive"`` with ``[scan] mode = "fly"`` measures in stages as the
stop-and-go adaptive design does (:mod:`acquisition.designs.adaptive_stages`: pilot, fit, refinement within
``budget_h``), but every stage is a set of **sweeps**: the light held at (φi, θi), the
detector's azimuth joint held, its zenith joint swept through the pole across the plane at
detector azimuth φi + 180° + ψ (ψ ∈ (−90°, 90°], the plane's azimuth relative to the
light's specular plane ψ = 0; the plane's other half, beyond the pole, is at φi + ψ, the
retro side). A sweep is written as configurations every :data:`LINE_STEP_DEG` of signed θo
(half a step off the pole, so the planes of one light share none; and at the zenith limit
and just beyond the minimum separation on either side of the light) and handed to the one
fly planner (:func:`acquisition.scans.fly.plan_fly`), which groups them into the plane's path,
cuts it where the rig cannot measure (the detector passing the light closer than
``min_separation_deg``, the zenith limits, occlusion) and orders the paths.

1. **pilot**: the specular plane ψ = 0 at ``pilot_steps`` θi from 0 to the zenith limit
   (isotropic: φi = 0; anisotropic: ``pilot_azimuths`` φi over [0°, 180°)), flown at the
   campaign's speed (``[scan]``: no lobe is known yet). It passes the retro-reflection
   direction at the rig's minimum separation.
2. **fit**: :func:`acquisition.designs.adaptive_stages.fit_lobe` of all samples (the stop-and-go design's).
3. **velocity profile** (:func:`speed_profile`): from the fitted Cook–Torrance along each
   path, the local length scale ℓ(s) = √(f_max / |f''(s)|) [deg of the sweep joint] (the
   lobe's σ at a Gaussian peak; long on the diffuse background); the second-order desmear
   (:mod:`processing.smear`) holds while the smear per window w ≲ κ ℓ — H2 measured the
   corrected readings within the noise up to 4.5° per window on the demo lobe (m = 0.25,
   ℓ ≈ 20° at its peak), so κ = :data:`SMEAR_PER_SCALE` keeps a factor 2 under that. The
   velocity is κ ℓ / T_int, the worst over each speed piece, capped by the sweep axis's
   maximum and rounded down to a level of :data:`SPEED_LEVELS` per halving (few segments:
   each one starts and ends at rest). A sharper fitted lobe slows down at its peak only.
4. **spread** (stage 1, ``first_stage_fraction`` of the budget, the counterpart of the
   stop-and-go design's lobe-warped stage) and **refine** (every later stage,
   ``stage_fraction``, the last what is left): the samples are reconstructed
   (:class:`processing.scattered.ScatteredBRDF`, the lobe's warp, the fit as the prior) with
   ``groups`` = the sweep of each sample, so a residual r_j is the sample predicted with its
   whole path left out — the error *between* paths, which is what new paths remove.
   Candidate sweeps (θi every :data:`CANDIDATE_THETA_STEP_DEG`,
   ψ on :data:`CANDIDATE_PSI_DEG` — dense near the specular plane, where a narrow lobe falls
   between planes, most of all near grazing, where a small ψ moves the half vector by
   ψ sin θ / (2 cos θd) —, for an anisotropic sample φi every
   :data:`CANDIDATE_PHI_STEP_DEG`) are scored at points
   every :data:`CANDIDATE_POINT_DEG` along them, in the
   reconstruction's embedding (u(θh), s·ωd, reciprocal copies; φd faded out within 2° of
   θh = 0, where it means nothing). A point at distance d from the data gains
   ê² · min(16, (d/δ̄)⁴): ê² the mean of e_j = cos²θi max(r_j² − σ_j², 0) over its
   :data:`ERROR_NEIGHBOURS` nearest samples (plus 5 % of
   the mean, so a region of pure noise is still covered by distance), δ̄ their mean
   *reach* (each sample's distance to the nearest sample of another path: the distance at
   which its path-out residual was made; the fourth power is the squared bias of a local
   linear fit); the spread stage's gain is d² alone (coverage, lobe-warped). A sweep's gain
   is the sum over its points, divided by its cost (the stages' motion per sweep so far
   plus its length at the axis maximum); sweeps are chosen greedily (largest, ties to the
   first candidate), the distances updated after each, until the stage's fly plan fills
   its share; the stage's planned seconds are :func:`acquisition.scans.fly.estimate_fly`'s
   ``total_s`` of its own plan. Nothing random: the decisions are a pure function of the
   data, the scores compared rounded to :data:`acquisition.designs.adaptive_model.DECISION_DIGITS`
   significant digits (a resume under other BLAS rounding decides the same).
5. Stages go on until the planned hours reach ``budget_h`` (a remainder below
   :data:`acquisition.designs.adaptive_stages.MIN_STAGE_FRACTION` of a stage is not spent) or the
   region estimate (:func:`acquisition.designs.adaptive_stages.region_estimate` on the path-out
   residuals) reaches ``target_error``.

Measured (the demo rig and campaign, ``[design] kind = "adaptive"``, ``[scan] mode = "fly"``;
the validation error of :mod:`acquisition.study.tradeoff`, 20,000 pairs to 80°, of the study's own
reconstruction; stop-and-go adaptive on the same campaign without ``[scan]``):

=========  ==================  =====================  ====================  ======================
budget     demo, fly           demo, stop-and-go      MERL 2 lobes, fly     MERL, stop-and-go
=========  ==================  =====================  ====================  ======================
0.1 h      1.66 % (8.9k)       1.26 % (273)           5.9 % (8.7k)          7.2 % (269)
0.25 h     0.44 % (25k)        0.86 % (915)           1.24 % (24k)          2.5 % (885)
0.5 h      0.20 % (53k)        0.54 % (2.2k)          1.03 % (51k)          1.41 % (2.1k)
1 h        0.27 % (112k)       0.31 % (5.0k)          1.08 % (107k)         0.92 % (4.7k)
=========  ==================  =====================  ====================  ======================

(samples in brackets). From 0.25 h on the sweeps beat stop-and-go by about 2×, the sharp
(m = 0.08) lobe included — the refinement puts planes ψ = 0.5…9° from the specular plane at
θi = 65…80° —, but they level off beyond 0.5 h (the reconstruction's k: 50 by the path-out
LOO; k = 100 gives 0.82 % on the MERL sample at 0.5 h), and at 0.1 h the ~45 sweeps are too few.

The runner is :mod:`acquisition.run.staged` with the policy
:data:`acquisition.designs.adaptive_fly_model.ADAPTIVE_FLY_STAGES` (one growing fly plan in one folder, every
stage journalled before it runs); :func:`adaptive_fly_study` is that runner, simulated into a
temporary folder.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

from acquisition.designs.adaptive import zenith_limit

log = logging.getLogger(__name__)

__all__ = ["FlyStage", "Sweep", "sweep_configurations", "pilot_sweeps", "fly_stage", "speed_profile",
           "LINE_STEP_DEG", "SMEAR_PER_SCALE", "CANDIDATE_PSI_DEG"]

#: Configurations along a sweep every this many degrees of signed θo (the path's feasibility
#: and ends; the readings are as dense as the velocity and the reading interval make them).
LINE_STEP_DEG = 2.5
#: Configurations are added this far beyond the minimum separation on either side of the light.
NEAR_LIGHT_MARGIN_DEG = 0.25
#: κ: the smear per integration window allowed, as a fraction of the lobe's local length
#: scale ℓ (module notes, 3): half of what H2 measured to hold within the noise.
SMEAR_PER_SCALE = 0.11
#: Velocity levels per halving (the profile is rounded down to v_max · 2^(−k/SPEED_LEVELS)).
SPEED_LEVELS = 2
#: The fitted model is evaluated along a path every this many degrees for ℓ(s): the scale of
#: the desmear stencil (a kink of the model, e.g. the V-cavity shadowing, is no lobe).
PROFILE_STEP_DEG = 1.0
#: Candidate sweep planes ψ [deg] relative to the specular plane (both signs, and 90°).
CANDIDATE_PSI_DEG = (0.0, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 5.5, 7.0, 9.0, 12.0, 15.0, 20.0, 25.0, 32.0, 40.0, 50.0, 60.0,
                     75.0, 90.0)
#: Candidate light zeniths every this many degrees (from 0 to the zenith limit).
CANDIDATE_THETA_STEP_DEG = 2.5
#: Candidate light azimuths every this many degrees (anisotropic samples only).
CANDIDATE_PHI_STEP_DEG = 30.0
#: Candidate points along a sweep every this many degrees of θo (the scoring's, not the readings').
CANDIDATE_POINT_DEG = 2.0
#: Samples whose mean error gives a candidate point's error density.
ERROR_NEIGHBOURS = 16
#: Sweeps chosen per stage at most (a guard; the budget ends a stage long before).
MAX_SWEEPS_PER_STAGE = 2000
#: Meta key of stage n's record, and of the assessment after the last stage.


@dataclass(frozen=True)
class Sweep:
    """One sweep: the light at (φi, θi) [deg], the detector's plane at ψ [deg] from the light's
    specular plane (module notes); ``half`` 0 the whole plane, +1 its specular half only
    (φo = φi + 180° + ψ), −1 its retro half (φo = φi + ψ). Two halves of one plane chosen
    are flown as one path through the pole (the fly planner groups a plane's configurations)."""

    phi_i: float
    theta_i: float
    psi: float
    half: int = 0

    def key(self) -> tuple:
        return (round(self.phi_i, 6), round(self.theta_i, 6), round(self.psi, 6), int(self.half))

    def to_json(self) -> list:
        return [self.phi_i, self.theta_i, self.psi, self.half]

    @classmethod
    def from_json(cls, v) -> "Sweep":
        return cls(float(v[0]), float(v[1]), float(v[2]), int(v[3]) if len(v) > 3 else 0)


@dataclass(frozen=True)
class FlyStage:
    """One stage of an adaptive fly campaign (its journal record): the sweeps it flies and why.

    ``configurations`` are the stop-and-go configurations (φi, θi, φo, θo) [deg] the fly plan
    was built on, in its plan order, with indices ``index_base`` + position (unique over the
    campaign); ``items`` the stage's fly items (:meth:`acquisition.scans.fly.FlyItem.to_json`, point
    ordinals and configurations relative to the stage, segment ordinals too), so a resumed
    run flies exactly them. ``planned_s`` the stage's :func:`~acquisition.scans.fly.estimate_fly`
    total, ``readings`` its readings and points. ``fit`` the Cook–Torrance fitted before it
    (the velocity profile's; None for the pilot), ``error`` the error estimate that placed it.
    """

    number: int
    kind: str  # "pilot" or "refine"
    sweeps: tuple[Sweep, ...]
    configurations: tuple[tuple[float, ...], ...]  # (phi_i, theta_i, phi_o, theta_o) columns
    index_base: int
    items: tuple[dict, ...]
    planned_s: float
    readings: int
    estimate: dict = field(default_factory=dict)
    fit: dict | None = None
    error: dict | None = None
    note: str = ""

    def __len__(self) -> int:
        """The samples it measures (readings of its segments and its points)."""
        return int(self.readings)

    @property
    def n_configurations(self) -> int:
        return len(self.configurations[0]) if self.configurations else 0

    def to_record(self) -> dict:
        return {"stage": self.number, "kind": self.kind, "sweeps": [s.to_json() for s in self.sweeps],
                "configurations_deg": [list(c) for c in self.configurations], "index_base": self.index_base,
                "items": list(self.items), "planned_s": self.planned_s, "readings": self.readings,
                "estimate": dict(self.estimate), "fit": self.fit, "error_estimate": self.error, "note": self.note}

    @classmethod
    def from_record(cls, r: dict) -> "FlyStage":
        return cls(int(r["stage"]), str(r["kind"]), tuple(Sweep.from_json(s) for s in r["sweeps"]),
                   tuple(tuple(float(v) for v in c) for c in r["configurations_deg"]), int(r["index_base"]),
                   tuple(r["items"]), float(r["planned_s"]), int(r["readings"]), dict(r["estimate"]), r["fit"],
                   r["error_estimate"], str(r.get("note", "")))


def sweep_configurations(campaign, rig, sweeps, step_deg: float = LINE_STEP_DEG):
    """(φi, θi, φo, θo) [deg] along the sweeps (module notes), and the sweep of each; every
    sweep from −limit to +limit in signed θo, half a step off the pole."""
    from drivers.kinematics import wrap_deg

    zmax = zenith_limit(campaign, rig)
    grid = np.arange(0.5 * step_deg, zmax + 1e-9, step_deg)
    grid = np.union1d(grid, [zmax])
    sep = float(rig.geometry.min_separation_deg) + NEAR_LIGHT_MARGIN_DEG
    parts = []
    for k, s in enumerate(sweeps):
        # both sides of the light on the retro half, just beyond the minimum separation: a
        # coarse step would otherwise end the path short of the retro-reflection direction
        near = [v for v in (s.theta_i - sep, s.theta_i + sep) if 0.0 < v <= zmax]
        side = np.union1d(grid, near)
        t = np.concatenate([-side[::-1], side])
        if s.half:
            t = t[t * s.half > 0]
        fwd = t >= 0
        phi_o = np.where(fwd, s.phi_i + 180.0 + s.psi, s.phi_i + s.psi)
        parts.append((np.full(len(t), s.phi_i), np.full(len(t), s.theta_i), phi_o, np.abs(t), np.full(len(t), k)))
    if not parts:
        return tuple(np.zeros(0) for _ in range(4)), np.zeros(0, dtype=np.int64)
    p_i, t_i, p_o, t_o, which = (np.concatenate([p[j] for p in parts]) for j in range(5))
    return (wrap_deg(p_i), t_i, wrap_deg(p_o), t_o), which.astype(np.int64)


def pilot_sweeps(campaign, rig) -> list[Sweep]:
    """The pilot's sweeps: the specular plane at ``pilot_steps`` θi (and ``pilot_azimuths`` φi)."""
    d = campaign.design
    t = np.linspace(0.0, zenith_limit(campaign, rig), d.pilot_steps)
    phis = [0.0] if campaign.isotropic else [180.0 * k / d.pilot_azimuths for k in range(d.pilot_azimuths)]
    return [Sweep(float(p), float(th), 0.0) for p in phis for th in t]


# -- the velocity profile ----------------------------------------------------------------------
def speed_profile(campaign, rig, fit: dict | None):
    """The ``speed(s, path)`` hook of :func:`acquisition.scans.fly.plan_fly` for a fitted lobe
    (module notes, 3); None (the campaign's speed) without a fit."""
    from acquisition.designs.adaptive_model import sample_directions
    from acquisition.scans.fly import SPEED_PIECE_DEG, SWEEP_JOINT, fly_velocity_deg_s
    from drivers.detector_timing import detector_timing
    from drivers.kinematics import joints_to_angles
    from processing.models import CookTorrance

    if fit is None:
        return None
    model = CookTorrance(fit["kd"], fit["ks"], fit["roughness"], fit["ior"])
    t_int = detector_timing(rig.detector).integration_s(campaign.exposures_s[0])
    v0 = fly_velocity_deg_s(campaign, rig)
    vmax = float(rig.axes[SWEEP_JOINT].max_velocity_deg_s)
    cache: dict = {}

    def profile(path):
        key = (tuple(sorted(path.start_deg.items())), tuple(sorted(path.end_deg.items())))
        if key not in cache:
            length = path.length_deg
            n = max(5, int(math.ceil(length / PROFILE_STEP_DEG)) + 1)
            s = np.linspace(0.0, 1.0, n)
            angles = joints_to_angles(rig.kinematics, path.at_fraction(s))
            wi, wo = sample_directions(*(np.asarray(a, dtype=np.float64) for a in angles))
            f = np.asarray(model.eval(wi, wo), dtype=np.float64)
            f = f.mean(axis=-1) if f.ndim == 2 else f
            h = length / (n - 1)
            d2 = np.abs(np.gradient(np.gradient(f, h), h))
            scale = np.sqrt(max(float(f.max()), 1e-300) / np.maximum(d2, 1e-300))  # ℓ(s) [deg]
            cache[key] = (s, np.minimum(SMEAR_PER_SCALE * scale / t_int, vmax), length)
        return cache[key]

    def speed(s, path):
        grid, v, length = profile(path)
        half = 0.5 * SPEED_PIECE_DEG / max(length, 1e-9)
        near = (grid >= s - half - 1e-12) & (grid <= s + half + 1e-12)
        worst = float(v[near].min()) if near.any() else float(np.interp(s, grid, v))
        level = math.floor(SPEED_LEVELS * math.log2(vmax / max(worst, 1e-9)) + 1e-9)
        return vmax * 2.0 ** (-level / SPEED_LEVELS) / v0

    speed.fit = fit  # type: ignore[attr-defined]  # for the record (mypy knows no function attributes)
    return speed


# -- a stage ---------------------------------------------------------------------------------------
def fly_stage(campaign, rig, sweeps, number: int, kind: str, base: int, fit, error, note: str = ""):
    """The stage flying ``sweeps`` (its plan built now), and its fly plan."""
    from acquisition.planner import plan_configurations
    from acquisition.scans.fly import plan_fly
    from drivers.kinematics import classify

    (p_i, t_i, p_o, t_o), _ = sweep_configurations(campaign, rig, sweeps)
    reason, _ = classify(rig.kinematics, rig.geometry, rig.limits, p_i, t_i, p_o, t_o)
    ok = np.asarray(reason) == 0
    if not ok.any():
        raise ValueError(f"{campaign.path}: design: no sweep of stage {number} can be measured on rig {rig.name!r}")
    plan = plan_configurations(campaign, rig, p_i[ok], t_i[ok], p_o[ok], t_o[ok], reorder=False)
    fly = plan_fly(campaign, rig, plan, speed=speed_profile(campaign, rig, fit))
    cfg = tuple(tuple(float(v) for v in getattr(plan, k)) for k in ("phi_i", "theta_i", "phi_o", "theta_o"))
    stage = FlyStage(number, kind, tuple(sweeps), cfg, base, tuple(it.to_json() for it in fly.items),
                     float(fly.estimate["total_s"]), int(fly.readings + len(fly.points)),
                     {k: float(v) for k, v in fly.estimate.items()}, fit, error, note)
    return stage, fly


def build_fly_plan(campaign, rig, stages):
    """The campaign's growing fly plan: the stages' plans concatenated (their recorded angles,
    indices ``index_base`` + position) and their recorded items, ordinals shifted — so a plan
    rebuilt from the journal's records is the plan that ran."""
    from acquisition.planner import Plan, plan_configurations
    from acquisition.scans.fly import FlyItem, FlyPlan, estimate_fly
    from drivers.detector_timing import detector_timing

    parts, items, offset, segs = [], [], 0, 0
    for st in stages:
        p = plan_configurations(campaign, rig, *st.configurations, reorder=False)
        if len(p) != st.n_configurations:
            raise ValueError(f"{campaign.path}: adaptive fly stage {st.number} repeats a configuration; "
                             "its record is corrupt")
        parts.append(p)
        for d in st.items:
            it = FlyItem.from_json(d)
            ordinal = it.ordinal + (offset if it.kind == "point" else segs)
            items.append(FlyItem(it.kind, ordinal, tuple(c + offset for c in it.configurations), it.segment, it.count))
        segs += sum(1 for d in st.items if d["kind"] == "segment")
        offset += len(p)
    names = list(parts[0].joints)

    def cat(key):
        return np.concatenate([getattr(p, key) for p in parts])

    index = np.concatenate([st.index_base + np.arange(st.n_configurations) for st in stages]).astype(np.int64)
    estimate: dict[str, float] = {}
    for st in stages:
        for k, v in st.estimate.items():
            estimate[k] = estimate.get(k, 0.0) + float(v)
    plan = Plan(campaign, rig, cat("phi_i"), cat("theta_i"), cat("phi_o"), cat("theta_o"),
                {n: np.concatenate([p.joints[n] for p in parts]) for n in names}, index,
                int(sum(st.n_configurations for st in stages)), {}, estimate)
    exposure = campaign.exposures_s[0]
    timing = detector_timing(rig.detector)
    fly = FlyPlan(plan, items, timing.integration_s(exposure), timing.reading_interval_s(exposure))
    fly.estimate = estimate_fly(fly)
    plan.estimate = dict(fly.estimate)
    return fly


def pilot_fly_stage(campaign, rig):
    """Stage 0 (module notes, 1); refused when it alone exceeds the budget (``design.budget_h``)."""
    stage, _ = fly_stage(campaign, rig, pilot_sweeps(campaign, rig), 0, "pilot", 0, None, None,
                         "specular planes (through the retro-reflection direction)")
    d = campaign.design
    if stage.planned_s > d.budget_h * 3600.0:
        raise ValueError(f"{campaign.path}: design.budget_h: {d.budget_h:g} h is less than the fly pilot alone "
                         f"({stage.planned_s / 3600.0:.3g} h planned with pilot_steps = {d.pilot_steps}); raise "
                         "budget_h or lower pilot_steps")
    return stage
