"""Collision rules enforced along every move, not only at its ends.

The planner only measures configurations outside the rig's forbidden boxes
(``[[geometry.collision]]``), but the arms move simultaneously on trapezoidal profiles, and
the straight path between two allowed configurations can cross a box. :class:`CollisionGuard`
wraps any :class:`~drivers.roles.AxisGroup`: before a move it samples the simultaneous path
(each axis on its own profile, :mod:`drivers.motion`); if the path enters a box it tries the
same move as single-axis legs in every order, and takes the first order whose legs all stay
clear; if none does, it refuses and sends nothing. A move that starts inside a box (after a
crash, say) may leave it.

The check of a path itself — sampled joint positions against the soft limits and the
collision boxes — is :func:`path_blocked` (the first reason a path is refused) and
:func:`path_point_reasons` (the reason at each point), for any path: a move's here, a fly
segment's straight line in the bench and the fly plan.
"""

from __future__ import annotations

import logging
from itertools import permutations
from typing import Any, Mapping, NamedTuple

import numpy as np

from .errors import DeviceError
from .kinematics import REASONS
from .motion import move_time_s, trapezoid_position
from .rig import RigConfig
from .rig_geometry import CollisionRule

log = logging.getLogger(__name__)

#: Points sampled along a move's path.
PATH_SAMPLES = 64
#: A path's point this far [deg] beyond a soft limit is still inside it: a point computed onto
#: the limit must not be refused for its rounding.
LIMIT_SLACK_DEG = 1e-9


class PathBlock(NamedTuple):
    """Why a joint-space path is refused (:func:`path_blocked`).

    reason : str
        ``"joint-limits"`` or ``"collision"`` (names of :data:`drivers.kinematics.REASONS`).
    rule : CollisionRule or None
        The collision box the path enters (``"collision"``).
    joint : str or None
        The joint that leaves its soft limits (``"joint-limits"``).
    point : int
        The first point of the path that is blocked (in the points' flattened order).
    """

    reason: str
    rule: CollisionRule | None
    joint: str | None
    point: int


def _points(rig: RigConfig, path_joints_deg: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """The path's joints as float arrays of one (broadcast) shape; a joint the rig has no soft
    limits for is refused (ValueError), not passed unchecked."""
    unknown = [k for k in path_joints_deg if k not in rig.axes]
    if unknown:
        raise ValueError(f"{rig.path}: the path names joint {unknown[0]!r}, which the rig has no axis for "
                         f"(axes: {', '.join(rig.axes)})")
    names = list(path_joints_deg)
    arrays = np.broadcast_arrays(*(np.asarray(path_joints_deg[k], dtype=float) for k in names))
    return dict(zip(names, arrays))


def _outside_limits(rig: RigConfig, points: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Per joint, the points beyond its soft limits (by more than :data:`LIMIT_SLACK_DEG`)."""
    limits = rig.limits
    return {k: (v < limits[k][0] - LIMIT_SLACK_DEG) | (v > limits[k][1] + LIMIT_SLACK_DEG) for k, v in points.items()}


def _inside_boxes(rig: RigConfig, points: Mapping[str, np.ndarray],
                  shape: tuple[int, ...]) -> list[tuple[CollisionRule, np.ndarray]]:
    """Per collision rule of the rig, the points inside its box."""
    return [(rule, np.broadcast_to(np.asarray(rule.hits(points), dtype=bool), shape))
            for rule in rig.geometry.collisions]


def path_point_reasons(rig: RigConfig, path_joints_deg: Mapping[str, Any]) -> np.ndarray:
    """Why each point of a joint-space path is forbidden, as codes of
    :data:`drivers.kinematics.REASONS` (int8, the points' broadcast shape): ``"joint-limits"``
    where a joint is beyond its soft limits (by more than :data:`LIMIT_SLACK_DEG`), else
    ``"collision"`` inside one of the rig's collision boxes, else 0 (clear).

    Raises
    ------
    ValueError
        The path names a joint the rig has no axis for.
    """
    points = _points(rig, path_joints_deg)
    shape = next(iter(points.values())).shape if points else ()
    outside = np.zeros(shape, dtype=bool)
    for beyond in _outside_limits(rig, points).values():
        outside |= beyond
    inside = np.zeros(shape, dtype=bool)
    for _, hits in _inside_boxes(rig, points, shape):
        inside |= hits
    codes = np.where(outside, REASONS.index("joint-limits"), np.where(inside, REASONS.index("collision"), 0))
    return codes.astype(np.int8)


def path_blocked(rig: RigConfig, path_joints_deg: Mapping[str, Any], *, may_leave: bool = False) -> PathBlock | None:
    """The first reason a joint-space path (every joint's positions at the same points, arrays
    that broadcast; the first point is the path's start) is refused, or None when it is clear:
    a joint beyond its soft limits (by more than :data:`LIMIT_SLACK_DEG`; the joints in the
    path's order), then a collision box it enters (the rig's order).

    ``may_leave``: a joint outside its limits at the start, or a box the start is inside, does
    not count — a move out of where a crash left the arms is allowed.

    Raises
    ------
    ValueError
        The path names a joint the rig has no axis for.
    """
    points = {k: v.ravel() for k, v in _points(rig, path_joints_deg).items()}
    shape = next(iter(points.values())).shape if points else (0,)
    for joint, beyond in _outside_limits(rig, points).items():
        if beyond.any() and not (may_leave and beyond[0]):
            return PathBlock("joint-limits", None, joint, int(np.argmax(beyond)))
    for rule, hits in _inside_boxes(rig, points, shape):
        if hits.any() and not (may_leave and hits[0]):
            return PathBlock("collision", rule, None, int(np.argmax(hits)))
    return None


class CollisionGuard:
    """An AxisGroup that never drives the arms into a forbidden box (see the module notes)."""

    def __init__(self, group: Any, rig: RigConfig) -> None:
        # group: an AxisGroup, as far as its methods go (the bench's buses combined are one
        # without being declared one); what else it has passes through __getattr__
        self.group, self.rig = group, rig
        self.axes = group.axes

    def __getattr__(self, name: str) -> Any:  # status(), recoveries, … of the wrapped group
        return getattr(self.group, name)

    def _path(self, start: Mapping[str, float], targets: Mapping[str, float]) -> dict[str, np.ndarray]:
        cfgs = self.rig.axes
        duration = float(move_time_s(start, targets, {n: cfgs[n].max_velocity_deg_s for n in targets},
                                     {n: cfgs[n].max_acceleration_deg_s2 for n in targets}))
        t = np.linspace(0.0, duration, PATH_SAMPLES)
        path = {n: np.full(PATH_SAMPLES, float(v)) for n, v in start.items()}
        for n, target in targets.items():
            path[n] = start[n] + trapezoid_position(t, target - start[n], cfgs[n].max_velocity_deg_s,
                                                     cfgs[n].max_acceleration_deg_s2)
        return path

    def path_block(self, start: Mapping[str, float], targets: Mapping[str, float]) -> PathBlock | None:
        """Why the simultaneous path from ``start`` to ``targets`` is refused, or None
        (:func:`path_blocked`; leaving a box, or limits, the arms are already outside of is allowed)."""
        return path_blocked(self.rig, self._path(start, targets), may_leave=True)

    def blocking_rule(self, start: Mapping[str, float], targets: Mapping[str, float]) -> CollisionRule | None:
        """The first collision box the simultaneous path enters, or None."""
        block = self.path_block(start, targets)
        return block.rule if block is not None else None

    def check(self, targets_deg: Mapping[str, float]) -> None:
        self.group.check(targets_deg)

    def move(self, targets_deg: Mapping[str, float], timeout_s: float) -> dict[str, float]:
        self.group.check(targets_deg)  # limits before anything else
        start = {n: float(v) for n, v in self.group.positions_deg().items()}
        targets = {n: float(v) for n, v in targets_deg.items()}
        block = self.path_block(start, targets)
        if block is None:
            return self.group.move(targets, timeout_s)
        what = (f"collision box {block.rule.name!r}" if block.rule is not None else
                f"the soft limits of {block.joint}")
        for order in permutations(targets):
            here, clear = dict(start), True
            for name in order:
                if self.path_block(here, {name: targets[name]}) is not None:
                    clear = False
                    break
                here[name] = targets[name]
            if clear:
                log.info("move through %s avoided: axes one at a time, %s", what, " > ".join(order))
                for name in order:
                    self.group.move({name: targets[name]}, timeout_s)
                return dict(self.group.positions_deg())
        passes = "passes through" if block.rule is not None else "leaves"
        raise DeviceError("axes", f"every way from {start} to {targets} {passes} {what}; nothing was moved")

    def positions_deg(self, timeout_s: float = 1.0) -> dict[str, float]:
        return self.group.positions_deg(timeout_s)

    def stop(self, timeout_s: float = 1.0) -> None:
        self.group.stop(timeout_s)

    def park(self, timeout_s: float) -> dict[str, float]:
        return self.move({n: a.park_deg for n, a in self.rig.axes.items()}, timeout_s)

    def close(self) -> None:
        self.group.close()
