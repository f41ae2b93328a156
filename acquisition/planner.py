"""The planner: campaign + rig -> the configurations to measure, in a fast order, with an
estimate of the hardware time.

1. The design's configurations: the grid's (all R⁴ cell pairs, or every combination of
   explicit lists), or those of a ``[design]`` (:mod:`acquisition.designs`: e.g. half-diff
   cell centres, whose structurally empty pairs are left out as "below-horizon" or
   "beyond-zenith-limit").
2. Left out: one configuration per symmetry class is measured (isotropy: only φo − φi
   matters; reciprocity: ωi and ωo swap), a feasible member where the class has one; the
   rest of the class is left out as "symmetry". Classes with no feasible member are left
   out by their members' own reasons (max-zenith, joint-limits, occlusion, collision).
3. Order: serpentine (boustrophedon) over the joints' distinct values, for several nestings
   of the joints, and the naive lexicographic order; the fastest under the rig's motion
   model wins — so the plan is never slower than the naive order. O(n log n): a million
   configurations plan in seconds.
4. Estimate: motion (trapezoid per axis, slowest axis, plus settle time — the model the
   drivers and the simulator use), captures (the time the detector really integrates over:
   on a Newport 1830-C its filter's window, not the exposure asked for) and references; the
   naive order's duration and a lower bound on any order, from the same model.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from itertools import permutations

import numpy as np

from acquisition.campaign import Campaign
from acquisition.designs import STRUCTURAL_REASONS
from acquisition.designs.base import Configurations
from acquisition.run.schedule import reference_counts, reference_time_s, takes_darks
from drivers.detector_timing import detector_timing
from drivers.kinematics import REASONS, classify, wrap_deg
from drivers.motion import move_time_s, trapezoid_time_s
from drivers.rig import RigConfig

log = logging.getLogger(__name__)

#: Angles are compared at this resolution [deg] when finding symmetric configurations.
ANGLE_QUANTUM_DEG = 1e-6


@dataclass
class Plan:
    """An ordered campaign: angles [deg] and joint targets [deg] per configuration."""

    campaign: Campaign
    rig: RigConfig
    phi_i: np.ndarray
    theta_i: np.ndarray
    phi_o: np.ndarray
    theta_o: np.ndarray
    joints: dict[str, np.ndarray]
    grid_index: np.ndarray  # position of each configuration in the full (lexicographic) grid, or design
    full_grid: int
    left_out: dict[str, int]
    estimate: dict[str, float] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.phi_i)

    def configuration(self, i: int) -> tuple[float, float, float, float]:
        return (float(self.phi_i[i]), float(self.theta_i[i]), float(self.phi_o[i]), float(self.theta_o[i]))

    def targets(self, i: int) -> dict[str, float]:
        return {name: float(v[i]) for name, v in self.joints.items()}

    def summary(self) -> dict:
        out = {
            "campaign": self.campaign.name,
            "rig": self.rig.name,
            "full_grid": self.full_grid,
            "left_out": dict(self.left_out),
            "to_measure": len(self),
            "estimate_s": dict(self.estimate),
        }
        design = self.campaign.design.summary()
        if design is not None:  # a uniform campaign's summary stays as it was before designs
            out["design"] = {**design, "max_zenith_deg": self.campaign.grid.max_zenith_deg}
        return out

    def to_json(self) -> dict:
        rows = [{"phi_i_deg": float(self.phi_i[i]), "theta_i_deg": float(self.theta_i[i]),
                 "phi_o_deg": float(self.phi_o[i]), "theta_o_deg": float(self.theta_o[i]),
                 "joints_deg": {n: float(v[i]) for n, v in self.joints.items()}} for i in range(len(self))]
        return {**self.summary(), "configurations": rows}


def _q(a) -> np.ndarray:
    return np.round(np.asarray(a) / ANGLE_QUANTUM_DEG).astype(np.int64)


def symmetry_keys(campaign: Campaign, phi_i, theta_i, phi_o, theta_o) -> np.ndarray:
    """(n, m) integer keys, equal exactly for configurations the symmetries make equivalent."""
    if campaign.isotropic:
        d = _q(np.mod(phi_o - phi_i, 360.0)) % _q(360.0)
        a = np.stack([_q(theta_i), _q(theta_o), d], axis=1)
        b = np.stack([_q(theta_o), _q(theta_i), (-d) % _q(360.0)], axis=1)
    else:
        a = np.stack([_q(np.mod(phi_i, 360.0)) % _q(360.0), _q(theta_i), _q(np.mod(phi_o, 360.0)) % _q(360.0),
                      _q(theta_o)], axis=1)
        b = a[:, [2, 3, 0, 1]]
    if not campaign.reciprocal:
        return a
    # the lexicographically smaller of the two: compare at the first differing column
    diff = a != b
    first = np.argmax(diff, axis=1)
    rows = np.arange(len(a))
    b_smaller = diff.any(axis=1) & (b[rows, first] < a[rows, first])
    return np.where(b_smaller[:, None], b, a)


def design_configurations(campaign: Campaign, rig: RigConfig | None = None) -> Configurations:
    """(φi, θi, φo, θo) [deg] of the campaign's full design in its order, and the structural
    code of each (0, or 1 + an index into :data:`acquisition.designs.STRUCTURAL_REASONS`; None:
    nothing is structurally empty, as on the uniform grid): the design's own
    (:meth:`acquisition.designs.base.DesignSettings.configurations`; an adaptive design's are
    its pilot's, which depend on the rig)."""
    return campaign.design.configurations(campaign, rig)


def classify_design(rig: RigConfig, phi_i, theta_i, phi_o, theta_o, structural=None):
    """:func:`drivers.kinematics.classify` of the configurations the design did not mark
    structurally empty; those get the codes ``len(REASONS) - 1 + structural`` (names in
    :data:`PLAN_REASONS`) and NaN joints."""
    if structural is None:
        return classify(rig.kinematics, rig.geometry, rig.limits, phi_i, theta_i, phi_o, theta_o)
    ok = structural == 0
    r, j = classify(rig.kinematics, rig.geometry, rig.limits, phi_i[ok], theta_i[ok], phi_o[ok], theta_o[ok])
    reason = np.where(ok, 0, len(REASONS) - 1 + structural.astype(np.int64)).astype(np.int8)
    reason[ok] = r
    joints = {}
    for name, v in j.items():
        joints[name] = np.full(len(phi_i), np.nan)
        joints[name][ok] = v
    return reason, joints


#: Every reason code of a plan: the rig's (drivers.kinematics.REASONS), then the design's.
PLAN_REASONS = REASONS + STRUCTURAL_REASONS


def reduce(campaign: Campaign, reason: np.ndarray, keys: np.ndarray, names=REASONS):
    """Indices of the configurations to measure (one per class, feasible first) and the
    left-out counts per reason (``names``: the reason of each code)."""
    n = len(reason)
    infeasible = (reason != 0).astype(np.int64)
    order = np.lexsort([np.arange(n), infeasible] + [keys[:, j] for j in range(keys.shape[1] - 1, -1, -1)])
    k = keys[order]
    new_class = np.ones(n, dtype=bool)
    new_class[1:] = np.any(k[1:] != k[:-1], axis=1)
    first = order[new_class]
    measured = first[reason[first] == 0]
    class_id = np.cumsum(new_class) - 1
    class_ok = np.zeros(new_class.sum(), dtype=bool)
    class_ok[class_id[new_class]] = reason[first] == 0
    member_ok = np.empty(n, dtype=bool)
    member_ok[order] = class_ok[class_id]
    left_out = {"symmetry": int(member_ok.sum() - len(measured))}
    for code, name in enumerate(names):
        if code:
            left_out[name] = int(np.sum(~member_ok & (reason == code)))
    return np.sort(measured), left_out


def path_motion_s(rig: RigConfig, joints: dict[str, np.ndarray], order: np.ndarray,
                  start: dict[str, float] | None = None) -> float:
    """Hardware seconds of motion to visit configurations in ``order`` (from ``start``)."""
    if len(order) == 0:
        return 0.0
    start = start or {n: a.park_deg for n, a in rig.axes.items()}
    paths = {name: np.concatenate([[start[name]], v[order]]) for name, v in joints.items()}
    moves = move_time_s({k: p[:-1] for k, p in paths.items()}, {k: p[1:] for k, p in paths.items()},
                        {k: rig.axes[k].max_velocity_deg_s for k in paths},
                        {k: rig.axes[k].max_acceleration_deg_s2 for k in paths})
    return float(np.sum(moves) + len(order) * rig.settle_s)


def serpentine_order(joints: dict[str, np.ndarray], nesting: tuple[str, ...]) -> np.ndarray:
    """Boustrophedon order: the first joint of ``nesting`` outermost, each inner joint's
    direction reversed every time the joints outside it change."""
    n = len(next(iter(joints.values())))
    group = np.zeros(n, dtype=np.int64)
    for name in nesting:
        rank = np.unique(np.round(joints[name], 3), return_inverse=True)[1].astype(np.int64)
        key = np.where(group % 2 == 0, rank, -rank)
        combined = group * (2 * n + 1) + (key + n)
        group = np.unique(combined, return_inverse=True)[1].astype(np.int64)
    return np.argsort(group, kind="stable")


def lower_bound_motion_s(rig: RigConfig, joints: dict[str, np.ndarray]) -> float:
    """A lower bound on the motion time of any order.

    Every configuration but the first is entered from another one, and that move changes at
    least one joint a — by at least g_a, the distance from the configuration's value of a to
    the nearest other value any configuration has on that axis. The move therefore takes at
    least min_a t_a(g_a) (t_a the axis's trapezoid time) plus settling. Summed over the
    configurations, minus the largest term, this bounds every path from below; it is exact
    for grids, and O(n log n) (a sort per axis, no pairwise search).
    """
    names = list(joints)
    n = len(joints[names[0]])
    if n < 2:
        return 0.0
    best = np.full(n, np.inf)
    for a in names:
        v = np.round(joints[a], 9)
        values, inverse = np.unique(v, return_inverse=True)
        if len(values) < 2:
            continue  # this axis never moves
        gaps = np.diff(values)
        left = np.concatenate([[np.inf], gaps])   # to the next lower value
        right = np.concatenate([gaps, [np.inf]])  # to the next higher value
        g = np.minimum(left, right)[inverse]
        axis = rig.axes[a]
        best = np.minimum(best, trapezoid_time_s(np.where(np.isfinite(g), g, 0.0), axis.max_velocity_deg_s,
                                                 axis.max_acceleration_deg_s2))
    best = np.where(np.isfinite(best), best, 0.0)
    return float(best.sum() - best.max() + (n - 1) * rig.settle_s)


def capture_time_s(campaign: Campaign, rig: RigConfig) -> float:
    """Hardware seconds of one configuration's captures (every exposure, every repeat): the
    time each integrates over plus the detector's readout, as the detector describes itself
    (:func:`drivers.detector_timing.detector_timing`)."""
    if rig.detector is None:  # check_capture refuses such a rig first
        raise ValueError(f"{rig.path}: the rig has no [detector]; nothing could be measured")
    timing = detector_timing(rig.detector)
    return campaign.repeats * sum(timing.integration_s(e) + timing.readout_s for e in campaign.exposures_s)


def check_capture(campaign: Campaign, rig: RigConfig) -> None:
    """Contradictions between the campaign's capture settings and the rig's devices."""
    driver = rig.detector.driver if rig.detector else None
    if driver is None:
        raise ValueError(f"{rig.path}: the rig has no [detector]; nothing could be measured")
    timing = detector_timing(rig.detector)
    if len(campaign.exposures_s) > 1 and not timing.camera:
        raise ValueError(f"{campaign.path}: capture.exposures_s: an exposure bracket {list(campaign.exposures_s)} "
                         f"needs a camera; the rig's detector {driver!r} takes one integration time")
    if takes_darks(campaign, rig) and rig.light is not None and rig.light.driver == "always-on":
        raise ValueError(f"{campaign.path}: reference.dark_every: the rig's light is always on (no shutter), "
                         f"so no dark measurement is possible; set dark_every = 0 or add a shutter")
    limits = timing.integration_limits_s()
    exposure = campaign.exposures_s[0]
    # a hair of tolerance, as the drivers allow: 1/60 s at 60 Hz is NPLC 1 whatever the rounding
    if limits is not None and not limits[0] * (1 - 1e-9) <= exposure <= limits[1] * (1 + 1e-9):
        raise ValueError(f"{campaign.path}: capture.exposures_s: {exposure:g} s cannot be the {driver} detector's "
                         f"integration time; it takes {limits[0]:g} ... {limits[1]:g} s on this rig")


def check_run(campaign: Campaign, rig: RigConfig) -> None:
    """Everything about a campaign on a rig that can be refused before planning."""
    check_capture(campaign, rig)
    if campaign.white_every_s:
        code, _ = classify(rig.kinematics, rig.geometry, rig.limits, *campaign.white_config_deg)
        if int(code):
            raise ValueError(f"{campaign.path}: reference.white_config_deg {list(campaign.white_config_deg)} cannot be "
                             f"measured on rig {rig.name!r}: {REASONS[int(code)]}")


def make_plan(campaign: Campaign, rig: RigConfig, *, configurations=None) -> Plan:
    """Plan a campaign on a rig (see the module notes).

    ``configurations``: (φi, θi, φo, θo [deg], structural codes or None) to plan in place of
    the campaign's full design — an adaptive design's stage (:mod:`acquisition.designs.adaptive_stages`),
    planned like any design: symmetry classes, feasibility per reason, order, estimate.
    """
    check_run(campaign, rig)
    phi_i, theta_i, phi_o, theta_o, structural = (design_configurations(campaign, rig) if configurations is None
                                                  else configurations)
    full = len(phi_i)
    reason, joints = classify_design(rig, phi_i, theta_i, phi_o, theta_o, structural)
    keys = symmetry_keys(campaign, phi_i, theta_i, phi_o, theta_o)
    keep, left_out = reduce(campaign, reason, keys, REASONS if structural is None else PLAN_REASONS)
    sel = {n: v[keep] for n, v in joints.items()}
    if len(keep):
        candidates = {"lexicographic": np.arange(len(keep))}
        names = list(sel)
        for nesting in permutations(names):
            if len(candidates) >= 7:
                break
            candidates["serpentine " + ">".join(nesting)] = serpentine_order(sel, nesting)
        times = {k: path_motion_s(rig, sel, o) for k, o in candidates.items()}
        best = min(times, key=times.__getitem__)
        order = candidates[best]
        log.info("plan order: %s (%.0f s of motion; lexicographic %.0f s)", best, times[best], times["lexicographic"])
    else:
        order, times, best = np.arange(0), {"lexicographic": 0.0}, "lexicographic"
    idx = keep[order]
    plan = Plan(campaign, rig, phi_i[idx], theta_i[idx], phi_o[idx], theta_o[idx],
                {n: v[idx] for n, v in joints.items()}, idx, full, left_out)
    plan.estimate = estimate(plan, times[best], times["lexicographic"], lower_bound_motion_s(rig, plan.joints))
    return plan


def check_something_to_measure(plan: Plan) -> None:
    """Refuse a plan with no configuration: a campaign whose grid (or design) the symmetry and
    the rig leave empty would otherwise "succeed" with 0 of 0 samples. One line naming the
    campaign file, its keys and what left every configuration out."""
    if len(plan):
        return
    reasons = ", ".join(f"{reason} {n:,}" for reason, n in plan.left_out.items() if n)
    raise ValueError(f"{plan.campaign.path}: {plan.campaign.design.keys(plan.campaign)} leaves no configuration "
                     f"to measure on rig {plan.rig.name!r} ({plan.rig.path}): all {plan.full_grid:,} left out "
                     f"({reasons or 'none planned'}); "
                     "expected a grid or design with at least one configuration the rig can measure")


def plan_configurations(campaign: Campaign, rig: RigConfig, phi_i_deg, theta_i_deg, phi_o_deg, theta_o_deg, *,
                        reorder: bool = True) -> Plan:
    """A plan for an arbitrary list of configurations [deg] (the scripted API's custom sequences).

    Every configuration must be feasible on the rig (a clear error names the first that is
    not); duplicates are measured once. ``reorder=False`` keeps the given order.
    """
    check_run(campaign, rig)
    phi_i, theta_i, phi_o, theta_o = (np.atleast_1d(np.asarray(a, dtype=float))
                                      for a in (phi_i_deg, theta_i_deg, phi_o_deg, theta_o_deg))
    phi_i, theta_i, phi_o, theta_o = np.broadcast_arrays(wrap_deg(phi_i), theta_i, wrap_deg(phi_o), theta_o)
    reason, joints = classify(rig.kinematics, rig.geometry, rig.limits, phi_i, theta_i, phi_o, theta_o)
    bad = np.flatnonzero(reason)
    if len(bad):
        i = int(bad[0])
        raise ValueError(f"configuration {i} (phi_i {phi_i[i]:g}, theta_i {theta_i[i]:g}, phi_o {phi_o[i]:g}, "
                         f"theta_o {theta_o[i]:g} deg) cannot be measured on rig {rig.name!r}: "
                         f"{REASONS[int(reason[i])]}")
    keys = np.stack([_q(phi_i), _q(theta_i), _q(phi_o), _q(theta_o)], axis=1)
    _, first = np.unique(keys, axis=0, return_index=True)
    keep = np.sort(first)
    sel = {n: v[keep] for n, v in joints.items()}
    order = np.arange(len(keep))
    if reorder and len(keep) > 1:
        candidates = [order] + [serpentine_order(sel, nest) for nest in list(permutations(sel))[:6]]
        order = min(candidates, key=lambda o: path_motion_s(rig, sel, o))
    idx = keep[order]
    plan = Plan(campaign, rig, phi_i[idx], theta_i[idx], phi_o[idx], theta_o[idx],
                {n: v[idx] for n, v in joints.items()}, idx, len(phi_i), {"duplicate": int(len(phi_i) - len(keep))})
    motion = path_motion_s(rig, plan.joints, np.arange(len(plan)))
    plan.estimate = estimate(plan, motion, path_motion_s(rig, sel, np.arange(len(keep))),
                             lower_bound_motion_s(rig, plan.joints))
    return plan


def estimate(plan: Plan, motion_s: float, naive_motion_s: float, bound_motion_s: float) -> dict[str, float]:
    c, rig = plan.campaign, plan.rig
    per = capture_time_s(c, rig)
    capture = len(plan) * per
    darks, whites = reference_counts(c, rig, len(plan), motion_s + capture)
    references = reference_time_s(rig, darks, whites, per)
    return {
        "motion_s": motion_s,
        "capture_s": capture,
        "references_s": references,
        "total_s": motion_s + capture + references,
        "naive_order_total_s": naive_motion_s + capture + references,
        "lower_bound_total_s": bound_motion_s + capture + references,
        "darks": darks,
        "whites": whites,
    }
