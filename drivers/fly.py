"""A fly-scan segment: one straight path in joint space, run as one move while the detector streams.

The motion model of a continuous scan, shared by the drivers (the bus runs it as one
``start_move``), the simulator (the photocell integrates along it) and the planner (its
duration). The joints that differ between ``start_deg`` and ``end_deg`` move; the others are
held. The *lead* joint — the one that travels furthest — follows the trapezoid of
:mod:`drivers.motion` at the segment's profile velocity and acceleration; every other moving
joint gets velocity and acceleration scaled by its share of the lead's travel, so all arrive
together and the path is the straight line between the two ends, at every instant:

    q(t) = start + (end − start) · s(t),   s(t) = trapezoid_position(t, L, v, a) / L

with L the lead's travel. A segment starts and ends at rest; a velocity profile along a
longer path (slower where the lobe is steep) is a sequence of segments, each at its own
velocity. Joint soft limits are intervals, so a segment whose two ends are inside them stays
inside them throughout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np
from numpy.typing import ArrayLike

from .motion import trapezoid_position, trapezoid_time_s

__all__ = ["FlySegment"]

#: Joints whose ends differ by less than this [deg] are held, not moved.
HELD_DEG = 1e-9


@dataclass(frozen=True)
class FlySegment:
    """A straight joint-space path from ``start_deg`` to ``end_deg`` (every joint named in both).

    ``velocity_deg_s`` and ``acceleration_deg_s2`` are the lead joint's profile (module notes).
    """

    start_deg: Mapping[str, float]
    end_deg: Mapping[str, float]
    velocity_deg_s: float
    acceleration_deg_s2: float
    _delta: dict = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if set(self.start_deg) != set(self.end_deg):
            raise ValueError(f"fly segment: start names joints {sorted(self.start_deg)}, end {sorted(self.end_deg)}")
        for name in ("velocity_deg_s", "acceleration_deg_s2"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"fly segment: {name} must be a positive number; got {v!r}")
        delta = {k: float(self.end_deg[k]) - float(self.start_deg[k]) for k in self.start_deg}
        if not any(abs(d) > HELD_DEG for d in delta.values()):
            raise ValueError("fly segment: start and end are the same position (nothing moves)")
        object.__setattr__(self, "_delta", delta)

    @property
    def moving(self) -> tuple[str, ...]:
        """The joints that move, in the order given."""
        return tuple(k for k, d in self._delta.items() if abs(d) > HELD_DEG)

    @property
    def lead(self) -> str:
        """The joint that travels furthest (the first such, on a tie)."""
        return max(self.moving, key=lambda k: abs(self._delta[k]))

    @property
    def length_deg(self) -> float:
        """The lead joint's travel L [deg]."""
        return abs(self._delta[self.lead])

    def velocities_deg_s(self) -> dict[str, float]:
        """Profile velocity per moving joint: the lead's, scaled by each joint's share of L."""
        L = self.length_deg
        return {k: self.velocity_deg_s * abs(self._delta[k]) / L for k in self.moving}

    def accelerations_deg_s2(self) -> dict[str, float]:
        """Profile acceleration per moving joint, scaled as the velocities are."""
        L = self.length_deg
        return {k: self.acceleration_deg_s2 * abs(self._delta[k]) / L for k in self.moving}

    @property
    def duration_s(self) -> float:
        """Rest to rest [s] (no settle: readings go on while the arms slow down)."""
        return float(trapezoid_time_s(self.length_deg, self.velocity_deg_s, self.acceleration_deg_s2))

    def fraction(self, t_s: ArrayLike) -> np.ndarray:
        """s(t) ∈ [0, 1]: how far along the path at ``t_s`` [s] after the start (vectorized)."""
        L = self.length_deg
        return trapezoid_position(t_s, L, self.velocity_deg_s, self.acceleration_deg_s2) / L

    def positions_deg(self, t_s: ArrayLike) -> dict[str, np.ndarray]:
        """Every joint's position [deg] at ``t_s`` [s] after the start (vectorized; held joints
        broadcast)."""
        s = self.fraction(t_s)
        return {k: float(self.start_deg[k]) + d * s for k, d in self._delta.items()}

    def at_fraction(self, s: ArrayLike) -> dict[str, np.ndarray]:
        """Every joint's position [deg] at path fraction ``s`` ∈ [0, 1]."""
        s = np.asarray(s, dtype=float)
        return {k: float(self.start_deg[k]) + d * s for k, d in self._delta.items()}

    def check_limits(self, limits: Mapping[str, tuple[float, float]],
                     max_velocity_deg_s: Mapping[str, float] | None = None,
                     max_acceleration_deg_s2: Mapping[str, float] | None = None) -> None:
        """Raise ValueError naming the joint if an end lies outside its soft limits, or a moving
        joint's profile exceeds its maximum velocity or acceleration."""
        for k in self._delta:
            if k not in limits:
                raise ValueError(f"fly segment: no soft limits for joint {k!r}")
            lo, hi = limits[k]
            for end, v in (("start", self.start_deg[k]), ("end", self.end_deg[k])):
                if not lo <= float(v) <= hi:
                    raise ValueError(f"fly segment: {k} {end} {float(v):g} deg is outside the soft limits "
                                     f"[{lo:g}, {hi:g}] deg")
        for what, given, vmax in (("velocity", self.velocities_deg_s(), max_velocity_deg_s),
                                  ("acceleration", self.accelerations_deg_s2(), max_acceleration_deg_s2)):
            if vmax is None:
                continue
            for k, v in given.items():
                if k in vmax and v > vmax[k] * (1 + 1e-12):
                    raise ValueError(f"fly segment: {k} {what} {v:g} exceeds the axis maximum {vmax[k]:g}")

    def to_json(self) -> dict:
        return {"start_deg": {k: float(v) for k, v in self.start_deg.items()},
                "end_deg": {k: float(v) for k, v in self.end_deg.items()},
                "velocity_deg_s": float(self.velocity_deg_s), "acceleration_deg_s2": float(self.acceleration_deg_s2)}

    @classmethod
    def from_json(cls, d: Mapping) -> "FlySegment":
        return cls(dict(d["start_deg"]), dict(d["end_deg"]), float(d["velocity_deg_s"]),
                   float(d["acceleration_deg_s2"]))
