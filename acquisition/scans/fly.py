"""The fly plan: a campaign's configurations as continuous paths the arms sweep while a meter streams.

:func:`plan_fly` starts from the stop-and-go plan (:func:`acquisition.planner.make_plan`: its
feasible configurations, joint targets and order) and builds the paths:

1. **Groups.** Configurations that differ only in the *sweep joint* (``detector_zenith``, on
   both kinematics of :data:`drivers.rig_geometry.KINEMATICS_JOINTS`) belong to one group.
   Where the detector zenith joint may go negative (its soft limits start below 0) the arm
   swings through the pole, so the configurations at detector azimuth φ and φ + 180° lie in
   one plane: each is written with the azimuth joint folded into (−90°, 90°] and the zenith
   negated where it was folded, and they are grouped by that plane.
2. **Feasibility along the path.** A group's path — from its smallest to its largest sweep
   value — is sampled every :data:`SAMPLE_DEG` and classified (:func:`drivers.kinematics.classify`
   on the path's angles, plus the soft limits and collision boxes on the path's own joints):
   the detector passing the light closer than ``min_separation_deg``, the zenith limit,
   occlusion. The path is cut around every infeasible stretch; each feasible run holding two
   or more configurations becomes a segment from its first to its last configuration
   (:class:`drivers.fly.FlySegment`, passing through all of them); a configuration alone in
   its run stays a stop-and-go point.
3. **Velocity.** ``[scan] velocity_deg_s``, or ``max_smear_deg`` over the integration window
   (:meth:`drivers.roles.DetectorTiming.integration_s`), capped by every moving axis's maximum
   scaled by its share of the lead's travel (the FlySegment's scaling); the acceleration
   likewise. A ``speed`` hook (``speed(s) -> factor`` of the path fraction s ∈ [0, 1], or a list
   of ``(s_start, s_end, factor)`` pieces; the adaptive design slows down where the lobe is
   steep) makes a path consecutive segments at their own velocities, split where the
   factor changes (evaluated on pieces of :data:`SPEED_PIECE_DEG`).
4. **Order.** Serpentine over the groups' fixed joints (as the planner orders stop-and-go
   configurations), tried for every nesting, the fastest under the motion model wins; each
   segment is then flown from whichever end is nearer to where the arms stand.
5. **Readings.** Back to back: the interval is the integration plus the readout for the
   simulated photocell, the meter's shortest buffered interval for a real meter
   (:meth:`drivers.roles.DetectorTiming.reading_interval_s`); ``count = ceil(duration / interval) + 1``, at most
   :data:`MAX_READINGS` (the Keithley 6485's buffer) — a longer segment is split.
6. **Estimate.** The planner's keys where they apply (``motion_s``: the moves to each item's
   start with settling; ``capture_s``: the points' captures and the segments' streams;
   ``references_s``, ``darks``, ``whites`` as the fly runner schedules them; ``total_s``),
   plus ``fly_s`` (the segments' streaming time, and on a Keithley 6485 the buffer's read-back
   after each segment, :attr:`drivers.roles.DetectorTiming.readback_s_per_reading`), ``readings``
   and ``time_per_reading_s`` (the total over every reading), and the stop-and-go plan's
   ``stop_and_go_total_s`` for comparison.

Cameras are refused (a camera frame needs the arms at rest: stop-and-go), as are detectors
without ``read_buffered``.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass, field, replace
from itertools import permutations
from typing import Callable, Sequence

import numpy as np

from acquisition.campaign import Campaign
from acquisition.planner import Plan, capture_time_s, make_plan, serpentine_order
from acquisition.run.journal import FLY_PLAN_META, Journal
from acquisition.run.schedule import dark_before as dark_before_items
from acquisition.run.schedule import reference_counts, reference_time_s
from drivers.detector_timing import detector_timing
from drivers.fly import FlySegment
from drivers.guard import path_point_reasons
from drivers.kinematics import classify, joints_to_angles, wrap_deg
from drivers.motion import move_time_s
from drivers.rig import RigConfig

log = logging.getLogger(__name__)

#: The joint a fly path sweeps, and the azimuth joint of the same arm (its plane).
SWEEP_JOINT = "detector_zenith"
PLANE_JOINT = "detector_azimuth"
#: Feasibility is checked along a path every this many degrees of the sweep joint.
SAMPLE_DEG = 0.1
#: A ``speed`` hook is evaluated on pieces of about this length [deg of the lead joint].
SPEED_PIECE_DEG = 5.0
#: Readings per segment at most (the Keithley 6485's buffer); longer segments are split.
MAX_READINGS = 2500


@dataclass(frozen=True)
class FlyItem:
    """One step of a fly plan: a segment flown while the meter streams, or a stop-and-go point.

    ``ordinal``: a point's plan position (:class:`~acquisition.planner.Plan` order), a
    segment's index among the plan's segments. ``configurations``: the plan positions of the
    configurations the item measures (a segment: those it passes through). ``count``: a
    segment's readings (0 for a point).
    """

    kind: str
    ordinal: int
    configurations: tuple[int, ...]
    segment: FlySegment | None = None
    count: int = 0

    def to_json(self) -> dict:
        out = {"kind": self.kind, "ordinal": self.ordinal, "configurations": list(self.configurations),
               "count": self.count}
        if self.segment is not None:
            out["segment"] = self.segment.to_json()
        return out

    @property
    def flown_segment(self) -> FlySegment:
        """A segment item's segment (a point has none: an error to ask)."""
        if self.segment is None:
            raise ValueError(f"fly plan: {self.kind} item {self.ordinal} has no segment; its record is corrupt")
        return self.segment

    @classmethod
    def from_json(cls, d) -> "FlyItem":
        seg = FlySegment.from_json(d["segment"]) if d.get("segment") else None
        return cls(d["kind"], int(d["ordinal"]), tuple(int(c) for c in d["configurations"]), seg, int(d["count"]))


@dataclass
class FlyPlan:
    """A fly campaign: the stop-and-go ``plan`` it was built from and the ``items`` in run order."""

    plan: Plan
    items: list[FlyItem]
    integration_s: float
    interval_s: float
    estimate: dict = field(default_factory=dict)

    @property
    def campaign(self) -> Campaign:
        return self.plan.campaign

    @property
    def rig(self) -> RigConfig:
        return self.plan.rig

    @property
    def segments(self) -> list[FlySegment]:
        return [it.flown_segment for it in self.items if it.kind == "segment"]

    @property
    def points(self) -> list[int]:
        return [it.ordinal for it in self.items if it.kind == "point"]

    @property
    def readings(self) -> int:
        return sum(it.count for it in self.items)

    def summary(self) -> dict:
        return {**self.plan.summary(), "estimate_s": dict(self.estimate),
                "fly": {"segments": len(self.segments), "points": len(self.points), "readings": self.readings,
                        "integration_s": self.integration_s, "interval_s": self.interval_s}}

    def to_json(self) -> dict:
        """What the journal's meta keeps (``fly_plan``): enough to resume on the same items."""
        return {"integration_s": self.integration_s, "interval_s": self.interval_s,
                "items": [it.to_json() for it in self.items], "estimate_s": dict(self.estimate)}

    def with_items(self, d: dict) -> "FlyPlan":
        """This plan with the items and schedule a journal recorded (:meth:`to_json`)."""
        return replace(self, items=[FlyItem.from_json(i) for i in d["items"]], integration_s=float(d["integration_s"]),
                       interval_s=float(d["interval_s"]), estimate=dict(d.get("estimate_s", self.estimate)))


def check_fly_detector(campaign: Campaign, rig: RigConfig) -> None:
    """Refuse a fly scan on a detector that cannot stream: a camera, or a meter without
    ``read_buffered``. One line naming the campaign key and the rig's detector."""
    driver = rig.detector.driver if rig.detector is not None else None
    where = f'{campaign.path}: scan.mode: "fly"'
    timing = detector_timing(rig.detector)
    if timing.camera:
        raise ValueError(f"{where} streams a photocell meter while the arms move; the rig's detector {driver!r} is a "
                         "camera, which measures stop-and-go only (remove [scan] or set mode = \"stop-and-go\")")
    if not timing.streams_buffered:
        raise ValueError(f"{where} needs a detector that streams buffered readings (read_buffered); the rig "
                         f"{rig.path}'s detector {driver!r} does not (use stop-and-go)")


def fly_velocity_deg_s(campaign: Campaign, rig: RigConfig) -> float:
    """The lead joint's velocity asked for: ``velocity_deg_s``, or ``max_smear_deg`` over the
    integration window (each segment caps it by its axes)."""
    scan = campaign.scan
    if scan.velocity_deg_s is not None:
        return float(scan.velocity_deg_s)
    return float(scan.max_smear_deg) / detector_timing(rig.detector).integration_s(campaign.exposures_s[0])


def _segment(rig: RigConfig, start: dict, end: dict, velocity: float) -> FlySegment:
    """A FlySegment at ``velocity`` (lead joint), capped so no moving axis exceeds its maxima."""
    delta = {k: abs(end[k] - start[k]) for k in start}
    lead = max(delta.values())
    moving = [k for k, d in delta.items() if d > 1e-9]
    # a hair under the caps: scaled back per joint (× |δ|/L) they must not round above a maximum
    v = min([velocity] + [rig.axes[k].max_velocity_deg_s * (lead / delta[k]) * (1 - 1e-12) for k in moving])
    a = min(rig.axes[k].max_acceleration_deg_s2 * (lead / delta[k]) * (1 - 1e-12) for k in moving)
    return FlySegment({k: float(x) for k, x in start.items()}, {k: float(x) for k, x in end.items()},
                      float(v), float(a))


def _fold(rig: RigConfig, joints: dict[str, float]) -> dict[str, float]:
    """The joints with the detector's azimuth folded into (−90, 90] (the zenith negated), when
    the zenith joint may go negative and the folded values are inside the soft limits."""
    if PLANE_JOINT not in joints or rig.limits[SWEEP_JOINT][0] >= 0:
        return joints
    a, z = float(wrap_deg(joints[PLANE_JOINT])), joints[SWEEP_JOINT]
    if a <= -90.0 or a > 90.0:
        a, z = float(wrap_deg(a + 180.0)), -z
    (alo, ahi), (zlo, zhi) = rig.limits[PLANE_JOINT], rig.limits[SWEEP_JOINT]
    if alo <= a <= ahi and zlo <= z <= zhi:
        return {**joints, PLANE_JOINT: a, SWEEP_JOINT: z}
    return joints


def path_reasons(rig: RigConfig, joints: dict[str, np.ndarray]) -> np.ndarray:
    """Why each point of a joint-space path cannot be measured (codes of
    :data:`drivers.kinematics.REASONS`, 0 = feasible): the angles classified, and the path's
    own joints against the soft limits and the collision boxes."""
    angles = joints_to_angles(rig.kinematics, joints)
    reason, _ = classify(rig.kinematics, rig.geometry, rig.limits, *angles)
    reason = np.asarray(reason, dtype=np.int8)
    return np.where(reason == 0, path_point_reasons(rig, joints), reason).astype(np.int8)


def _speed_pieces(speed, length_deg: float) -> list[tuple[float, float, float]]:
    """(s_start, s_end, factor) along a path of ``length_deg``, consecutive equal factors merged."""
    if speed is None:
        return [(0.0, 1.0, 1.0)]
    if callable(speed):
        n = max(1, int(math.ceil(length_deg / SPEED_PIECE_DEG)))
        edges = np.linspace(0.0, 1.0, n + 1)
        raw = [(float(a), float(b), float(speed(0.5 * (a + b)))) for a, b in zip(edges[:-1], edges[1:])]
    else:
        raw = sorted((float(a), float(b), float(f)) for a, b, f in speed)
        if not raw or abs(raw[0][0]) > 1e-9 or abs(raw[-1][1] - 1.0) > 1e-9 or \
                any(abs(p[1] - q[0]) > 1e-9 for p, q in zip(raw[:-1], raw[1:])):
            raise ValueError(f"fly speed pieces {raw!r}: expected consecutive (s_start, s_end, factor) covering [0, 1]")
    out: list[tuple[float, float, float]] = []
    for a, b, f in raw:
        if not (math.isfinite(f) and f > 0):
            raise ValueError(f"fly speed factor {f!r} at path fraction {a:g} ... {b:g}: expected a positive number")
        if out and abs(out[-1][2] - f) <= 1e-12:
            out[-1] = (out[-1][0], b, f)
        else:
            out.append((a, b, f))
    return out


@dataclass
class _Run:
    """A feasible stretch of one group's path: the fixed joints, its configurations (plan
    positions) and their sweep values, sorted."""

    fixed: dict[str, float]
    configs: list[int]
    sweep: list[float]


def _runs(rig: RigConfig, plan: Plan) -> list[_Run]:
    """Every group's path cut around its infeasible stretches (module notes, 1–2)."""
    names = list(plan.joints)
    if SWEEP_JOINT not in names:
        raise ValueError(f"{rig.path}: kinematics {rig.kinematics!r} has no {SWEEP_JOINT} joint to sweep")
    groups: dict[tuple, list[tuple[float, int, dict]]] = {}
    for i in range(len(plan)):
        j = _fold(rig, plan.targets(i))
        key = tuple(round(j[n], 6) for n in names if n != SWEEP_JOINT)
        groups.setdefault(key, []).append((j[SWEEP_JOINT], i, j))
    runs = []
    for members in groups.values():
        members.sort(key=lambda m: m[0])
        fixed = {n: v for n, v in members[0][2].items() if n != SWEEP_JOINT}
        z = np.array([m[0] for m in members])
        if len(members) == 1:
            runs.append(_Run(fixed, [members[0][1]], [float(z[0])]))
            continue
        n = max(2, int(math.ceil((z[-1] - z[0]) / SAMPLE_DEG)) + 1)
        grid = np.union1d(np.linspace(z[0], z[-1], n), z)
        path = {k: np.full(len(grid), v) for k, v in fixed.items()}
        path[SWEEP_JOINT] = grid
        ok = path_reasons(rig, path) == 0
        # run id of each sample: a new run after every infeasible sample
        run_id = np.cumsum(~ok)
        at = np.searchsorted(grid, z)
        current: _Run | None = None
        last_id = None
        for (zv, i, _), pos in zip(members, at):
            rid = int(run_id[pos]) if ok[pos] else None
            if rid is None:  # a configuration the plan found feasible but the path does not (never, within 1e-9)
                runs.append(_Run(fixed, [i], [float(zv)]))
                continue
            if current is None or rid != last_id:
                current = _Run(fixed, [], [])
                runs.append(current)
                last_id = rid
            current.configs.append(i)
            current.sweep.append(float(zv))
    return runs


def _move_s(rig: RigConfig, a: dict, b: dict) -> float:
    """The motion model's time from joints ``a`` to ``b`` (slowest axis), settling included."""
    return float(move_time_s(a, b, {k: rig.axes[k].max_velocity_deg_s for k in b},
                             {k: rig.axes[k].max_acceleration_deg_s2 for k in b}, rig.settle_s))


def _items_ordered(rig: RigConfig, plan: Plan, runs: list[_Run], velocity: float, interval: float,
                   speed) -> list[FlyItem]:
    """The runs in serpentine order (the fastest nesting), each segment from its nearer end."""
    names = list(plan.joints)
    rep = {n: np.array([r.fixed.get(n, np.mean(r.sweep)) if n != SWEEP_JOINT else np.mean(r.sweep) for r in runs])
           for n in names}
    park = {n: a.park_deg for n, a in rig.axes.items() if n in names}
    candidates = [np.arange(len(runs))] + [serpentine_order(rep, nest) for nest in list(permutations(names))[:6]]

    def ends(r: _Run, forward: bool):
        lo = {**r.fixed, SWEEP_JOINT: r.sweep[0]}
        hi = {**r.fixed, SWEEP_JOINT: r.sweep[-1]}
        return (lo, hi) if forward else (hi, lo)

    def walk(order):
        here, t, chosen = park, 0.0, []
        for k in order:
            r = runs[k]
            if len(r.configs) == 1:
                target = {**r.fixed, SWEEP_JOINT: r.sweep[0]}
                chosen.append((k, True))
                t += _move_s(rig, here, target)
                here = target
                continue
            fwd = _move_s(rig, here, ends(r, True)[0]) <= _move_s(rig, here, ends(r, False)[0])
            a, b = ends(r, fwd)
            t += _move_s(rig, here, a) + abs(b[SWEEP_JOINT] - a[SWEEP_JOINT]) / velocity
            chosen.append((k, fwd))
            here = b
        return t, chosen

    best = min((walk(o) for o in candidates), key=lambda w: w[0])[1]
    items: list[FlyItem] = []
    n_seg = 0
    for k, fwd in best:
        r = runs[k]
        if len(r.configs) == 1:
            items.append(FlyItem("point", r.configs[0], (r.configs[0],)))
            continue
        configs = r.configs if fwd else r.configs[::-1]
        a, b = ends(r, fwd)
        length = abs(b[SWEEP_JOINT] - a[SWEEP_JOINT])
        for s0, s1, factor in _speed_pieces(_for_path(speed, rig, a, b, velocity), length):
            for piece in _pieces_within_buffer(rig, a, b, s0, s1, velocity * factor, interval):
                seg, lo_s, hi_s = piece
                covered = tuple(c for c, zv in zip(configs, r.sweep if fwd else r.sweep[::-1])
                                if _on(zv, a[SWEEP_JOINT], b[SWEEP_JOINT], lo_s, hi_s))
                count = int(math.ceil(seg.duration_s / interval)) + 1
                items.append(FlyItem("segment", n_seg, covered, seg, count))
                n_seg += 1
    return items


def _for_path(speed, rig: RigConfig, a: dict, b: dict, velocity: float):
    """``speed`` as a function of s alone: one that takes two arguments gets the whole path
    (a FlySegment from ``a`` to ``b``, e.g. to map s to angles with ``at_fraction``) too."""
    if not callable(speed):
        return speed
    import inspect

    try:
        two = len([p for p in inspect.signature(speed).parameters.values()
                   if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]) >= 2
    except (TypeError, ValueError):  # a builtin without a signature: one argument
        two = False
    if not two:
        return speed
    path = _segment(rig, a, b, velocity)
    return lambda s: speed(s, path)


def _on(z: float, z0: float, z1: float, s0: float, s1: float) -> bool:
    """Whether sweep value ``z`` lies in the piece [s0, s1) of the path z0 → z1 (the last
    piece closed)."""
    s = (z - z0) / (z1 - z0)
    return s0 - 1e-9 <= s < s1 - 1e-9 or (s1 >= 1.0 - 1e-9 and abs(s - 1.0) <= 1e-9)


def _pieces_within_buffer(rig, a, b, s0, s1, velocity, interval):
    """FlySegments covering the fraction [s0, s1] of the path a → b at ``velocity``, split
    into equal parts until each holds at most :data:`MAX_READINGS` readings."""
    def at(s):
        return {k: a[k] + (b[k] - a[k]) * s for k in a}

    parts = 1
    while True:
        edges = np.linspace(s0, s1, parts + 1)
        segs = [(_segment(rig, at(p), at(q), velocity), float(p), float(q)) for p, q in zip(edges[:-1], edges[1:])]
        if all(math.ceil(s.duration_s / interval) + 1 <= MAX_READINGS for s, _, _ in segs):
            return segs
        parts += 1


def plan_fly(campaign: Campaign, rig: RigConfig, plan: Plan | None = None, *,
             speed: Callable[[float], float] | Sequence[tuple[float, float, float]] | None = None) -> FlyPlan:
    """The fly plan of a ``[scan] mode = "fly"`` campaign on a rig (module notes).

    Parameters
    ----------
    plan : Plan, optional
        The stop-and-go plan to build on (default: :func:`make_plan`).
    speed : callable or list of (s_start, s_end, factor), optional
        The velocity along each path as a factor of the campaign's, by path fraction:
        ``speed(s)``, or ``speed(s, path)`` with the whole path as a FlySegment (so that the
        factor may depend on where the path runs: ``path.at_fraction(s)`` gives its joints).

    Raises
    ------
    ValueError
        Not a fly campaign, a camera, a detector that does not stream (one line each).
    """
    if campaign.scan.mode != "fly":  # the fly plan's own input, not a dispatch (acquisition.methods does that)
        raise ValueError(f"{campaign.path}: not a fly scan (no [scan] mode = \"fly\")")
    check_fly_detector(campaign, rig)
    plan = plan if plan is not None else make_plan(campaign, rig)
    exposure = campaign.exposures_s[0]
    timing = detector_timing(rig.detector)
    integration, interval = timing.integration_s(exposure), timing.reading_interval_s(exposure)
    velocity = fly_velocity_deg_s(campaign, rig)
    items = _items_ordered(rig, plan, _runs(rig, plan), velocity, interval, speed) if len(plan) else []
    fly = FlyPlan(plan, items, integration, interval)
    fly.estimate = estimate_fly(fly)
    log.info("fly plan: %d segments (%d readings), %d points", len(fly.segments), fly.readings, len(fly.points))
    return fly


def item_start(fly: FlyPlan, item: FlyItem) -> dict[str, float]:
    """The joints an item starts at: a segment's start, a point's plan targets."""
    return dict(item.segment.start_deg) if item.segment is not None else fly.plan.targets(item.ordinal)


def item_end(fly: FlyPlan, item: FlyItem) -> dict[str, float]:
    return dict(item.segment.end_deg) if item.segment is not None else fly.plan.targets(item.ordinal)


def dark_before(campaign: Campaign, rig: RigConfig, items: Sequence[FlyItem]) -> set[int]:
    """The items a dark reference precedes: the first, and each item with which the
    configurations measured so far pass another multiple of ``dark_every``."""
    return dark_before_items(campaign, rig, [len(it.configurations) for it in items])


def estimate_fly(fly: FlyPlan) -> dict[str, float]:
    """Hardware seconds of a fly plan by the motion model (module notes, 6)."""
    c, rig = fly.campaign, fly.rig
    here = {n: a.park_deg for n, a in rig.axes.items() if n in fly.plan.joints}
    motion = fly_s = 0.0
    per = capture_time_s(c, rig)
    transfer = detector_timing(rig.detector).readback_s_per_reading
    points = 0
    for it in fly.items:
        start = item_start(fly, it)
        motion += _move_s(rig, here, start)
        if it.kind == "segment":
            fly_s += it.count * (fly.interval_s + transfer)  # the run, then its buffer read back
        else:
            points += 1
        here = item_end(fly, it)
    capture = points * per + fly_s
    darks, whites = reference_counts(c, rig, [len(it.configurations) for it in fly.items], motion + capture)
    references = reference_time_s(rig, darks, whites, per)
    total = motion + capture + references
    readings = fly.readings
    return {"motion_s": motion, "capture_s": capture, "references_s": references, "total_s": total,
            "darks": darks, "whites": whites, "fly_s": fly_s, "readings": readings, "points": points,
            "segments": len(fly.segments),
            "time_per_reading_s": total / max(readings + points, 1),
            "stop_and_go_total_s": float(fly.plan.estimate.get("total_s", 0.0)),
            "stop_and_go_per_configuration_s": float(fly.plan.estimate.get("total_s", 0.0)) / max(len(fly.plan), 1)}


#: Path ids are the sweep's (φi, θi, ψ) on this grid [deg] (the held joints are exact).
PATH_QUANTUM_DEG = 0.01


def path_ids(samples) -> np.ndarray:
    """Each sample's sweep as an integer id: (φi, θi, ψ) quantized (ψ folded into (−90°, 90°],
    so both halves of a plane are one path); a stop-and-go point is a path of its own kind."""
    psi = np.asarray(wrap_deg(np.asarray(samples.phi_o) - np.asarray(samples.phi_i) - 180.0), dtype=np.float64)
    flip = (psi <= -90.0) | (psi > 90.0)
    psi = np.where(flip, wrap_deg(psi + 180.0), psi)
    psi = np.where(np.asarray(samples.theta_o) < 0.05, 0.0, psi)  # at the pole every plane meets: any id
    key = np.stack([np.round(np.asarray(a, dtype=np.float64) / PATH_QUANTUM_DEG) for a in
                    (wrap_deg(samples.phi_i), samples.theta_i, psi)], axis=1)
    return np.unique(key, axis=0, return_inverse=True)[1].reshape(-1).astype(np.int64)


def fly_in_journal(journal: Journal, fly: FlyPlan) -> FlyPlan:
    """The fly plan a resumed journal recorded, or this one recorded now."""
    meta = journal.meta()
    if FLY_PLAN_META in meta:
        return fly.with_items(json.loads(meta[FLY_PLAN_META]))
    journal.set_meta(FLY_PLAN_META, json.dumps(fly.to_json()))
    return fly
