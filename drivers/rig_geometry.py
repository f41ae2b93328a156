"""The rig's declared geometry: its kinematics' joints, the ``[geometry]`` table and the
collision boxes — plain data, read with the rig file.

Kept apart from :mod:`drivers.kinematics` (the numerical maps between joints and
directions, on numpy arrays) so that loading a rig for ``gonio status`` or ``gonio move``
costs no numpy import.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Mapping

if TYPE_CHECKING:
    import numpy as np

KINEMATICS_JOINTS = {
    "two-arm": ("light_azimuth", "light_zenith", "detector_azimuth", "detector_zenith"),
    "rotating-sample": ("sample_rotation", "light_zenith", "detector_azimuth", "detector_zenith"),
}


@dataclass(frozen=True)
class CollisionRule:
    """A forbidden box in joint space: every listed joint inside its range at once.

    ``ranges`` maps a joint name (or ``"delta_azimuth"``, detector_azimuth − light_azimuth
    wrapped to (−180, 180], for two-arm rigs) to (low_deg, high_deg).
    """

    name: str
    ranges: Mapping[str, tuple[float, float]]

    def hits(self, joints: Mapping[str, "float | np.ndarray"]) -> "np.ndarray | bool":
        """Whether the joints (degrees: floats, or arrays that broadcast) are inside the box."""
        inside = None
        for joint, (lo, hi) in self.ranges.items():
            v: float | np.ndarray
            if joint == "delta_azimuth":
                from .kinematics import wrap_deg  # numpy, only when a plan or a move is checked

                v = wrap_deg(joints["detector_azimuth"] - joints["light_azimuth"])
            else:
                v = joints[joint]
            box = (v >= lo) & (v <= hi)
            inside = box if inside is None else inside & box
        assert inside is not None, f"collision rule {self.name!r} has no joint ranges"  # the rig file refuses one
        return inside


@dataclass(frozen=True)
class Geometry:
    """The rig's ``[geometry]`` table.

    light_distance_m, detector_distance_m : distances from the sample centre [m].
    detector_aperture_m : diameter of the detector's entrance aperture [m].
    min_separation_deg : the detector head occludes the light below this angle between ωi and ωo.
    max_zenith_deg : no direction beyond this zenith is measured.
    collisions : forbidden joint-space boxes.
    """

    light_distance_m: float = 0.5
    detector_distance_m: float = 0.3
    detector_aperture_m: float = 0.005
    min_separation_deg: float = 5.0
    max_zenith_deg: float = 85.0
    collisions: tuple[CollisionRule, ...] = ()

    @property
    def detector_solid_angle_sr(self) -> float:
        """Solid angle of the circular aperture seen from the sample centre: 2π(1 − cos α)."""
        half = self.detector_half_angle_rad
        return 4.0 * math.pi * math.sin(0.5 * half) ** 2  # = 2π(1 − cos α), without cancellation

    @property
    def detector_half_angle_rad(self) -> float:
        return math.atan2(0.5 * self.detector_aperture_m, self.detector_distance_m)
