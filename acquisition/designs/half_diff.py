"""The half-diff design: one configuration at the centre of every half/difference cell of
:mod:`processing.parametrization`'s "half-diff" grids (module notes of :mod:`acquisition.designs`).

```toml
[design]
kind = "half-diff"
theta_h_steps = 8         # θh cells, uniform in √θh over [0, 90°] (MERL's spacing)
theta_d_steps = 8         # θd cells, uniform over [0, 90°]
phi_d_steps = 8           # φd cells over [0, 360°); even when [symmetry] reciprocal = true
# phi_h_steps = 8         # φh cells over [0, 360°): only, and required, when isotropic = false
```
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

from .base import ZENITH_SLACK_DEG, StudyVariant

if TYPE_CHECKING:
    import numpy as np

    from drivers.config import Table
    from drivers.rig import RigConfig

    from .base import Configurations

#: The keys of ``kind = "half-diff"``.
HALF_DIFF_KEYS = ("theta_h_steps", "theta_d_steps", "phi_d_steps", "phi_h_steps")
_MAX_STEPS = 256


def _steps(v: int) -> str | None:
    return None if 1 <= v <= _MAX_STEPS else f"must lie in [1, {_MAX_STEPS}]"


@dataclass(frozen=True)
class HalfDiffDesign:
    """A half-diff design's cell counts (module notes); ``phi_h_steps`` is 1 (φh = 0) for an
    isotropic sample."""

    kind: str = "half-diff"
    theta_h_steps: int = 8
    theta_d_steps: int = 8
    phi_d_steps: int = 8
    phi_h_steps: int = 1

    KEYS: ClassVar[tuple[str, ...]] = HALF_DIFF_KEYS
    FOREIGN_NOTE: ClassVar[str] = ', not kind = "half-diff"'
    USES_GRID: ClassVar[bool] = False
    OWN_MATRIX: ClassVar[str | None] = "half-diff"
    STUDY_VALUE: ClassVar[str] = "resolution"

    @property
    def size(self) -> int:
        """Configurations in the full design."""
        return self.phi_h_steps * self.theta_h_steps * self.phi_d_steps * self.theta_d_steps

    @classmethod
    def parse(cls, t: Table | None, isotropic: bool, reciprocal: bool) -> HalfDiffDesign:
        assert t is not None  # kind = "half-diff" was read from the table
        th = t.get("theta_h_steps", int, check=_steps)
        td = t.get("theta_d_steps", int, check=_steps)
        pd = t.get("phi_d_steps", int, check=_steps)
        if reciprocal and pd % 2:
            raise t.error("phi_d_steps", f"must be even with [symmetry] reciprocal = true (reciprocity pairs φd with "
                                         f"φd + 180°); got {pd}")
        if isotropic:
            if t.has("phi_h_steps"):
                raise t.error("phi_h_steps", "applies to anisotropic samples; with [symmetry] isotropic = true φh = 0 "
                                             "suffices")
            ph = 1
        else:
            if not t.has("phi_h_steps"):
                raise t.error("phi_h_steps", "is required: the sample is not isotropic ([symmetry] isotropic = false), "
                                             "so φh is sampled too")
            ph = t.get("phi_h_steps", int, check=_steps)
        return cls("half-diff", th, td, pd, ph)

    def configurations(self, campaign: Any, rig: RigConfig | None) -> Configurations:
        return half_diff_configurations(self, campaign.grid.max_zenith_deg, campaign.reciprocal)

    def describe(self) -> str | None:
        h = f" × φh {self.phi_h_steps}" if self.phi_h_steps > 1 else ""
        tail = "" if self.phi_h_steps > 1 else " (φh = 0: isotropic)"
        return (f"half-diff cell centres, θh {self.theta_h_steps} (√-spaced){h} × θd {self.theta_d_steps} × "
                f"φd {self.phi_d_steps}{tail}")

    def summary(self) -> dict[str, Any] | None:
        return {"kind": self.kind, "theta_h_steps": self.theta_h_steps, "theta_d_steps": self.theta_d_steps,
                "phi_d_steps": self.phi_d_steps, "phi_h_steps": self.phi_h_steps}

    def keys(self, campaign: Any) -> str:
        steps = ", ".join(f"{k} = {getattr(self, k)}" for k in HALF_DIFF_KEYS
                          if k != "phi_h_steps" or self.phi_h_steps > 1)
        return f"[design] {steps} with [grid] max_zenith_deg = {campaign.grid.max_zenith_deg:g}"

    def matrix_resolution(self, campaign: Any) -> int | None:
        """``theta_h_steps``: its θh cells become the matrix's."""
        return self.theta_h_steps

    @classmethod
    def study_variant(cls, value: float, isotropic: bool, symmetry: str) -> StudyVariant:
        """θh = θd = φd = ``value`` steps (and φh too for an anisotropic sample)."""
        n = int(value)
        return StudyVariant(f"half-diff{n}-{symmetry}", f"half-diff {n}", [],
                            ['kind = "half-diff"', f"theta_h_steps = {n}", f"theta_d_steps = {n}", f"phi_d_steps = {n}",
                             *([] if isotropic else [f"phi_h_steps = {n}"])])

    @classmethod
    def study_label(cls, value: float) -> str:
        return f"half-diff {int(value)} steps"

    @classmethod
    def study_point(cls, value: float) -> str:
        return f"N={int(value)}"


def half_diff_cell_angles(design: HalfDiffDesign) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(θh, φh, θd, φd) [rad] of every cell centre of the full design, in its order (module
    notes), as flat arrays."""
    import numpy as np

    from processing.geometry import HemisphereGrid

    theta_h = HemisphereGrid(design.theta_h_steps, np.pi / 2, "sqrt").theta_centers
    theta_d = HemisphereGrid(design.theta_d_steps, np.pi / 2).theta_centers
    phi_d = HemisphereGrid(design.phi_d_steps).phi_centers
    phi_h = HemisphereGrid(design.phi_h_steps).phi_centers if design.phi_h_steps > 1 else np.zeros(1)
    a, b, c, d = np.meshgrid(phi_h, theta_h, phi_d, theta_d, indexing="ij")
    return b.ravel(), a.ravel(), d.ravel(), c.ravel()


def half_diff_configurations(design: HalfDiffDesign, max_zenith_deg: float = 90.0,
                             reciprocal: bool = False) -> Configurations:
    """(φi, θi, φo, θo) [deg] of the design's cell centres (φ wrapped to (−180°, 180°]) and
    each one's structural code: 0, or 1 + the index into :data:`STRUCTURAL_REASONS`."""
    import numpy as np

    from drivers.kinematics import wrap_deg
    from processing.geometry import half_diff_to_directions, vector_to_spherical

    th, ph, td, pd = half_diff_cell_angles(design)
    wi, wo = half_diff_to_directions(th, ph, td, pd)
    ti, pi_ = (np.degrees(a) for a in vector_to_spherical(wi))
    to, po = (np.degrees(a) for a in vector_to_spherical(wo))
    pi_, po = wrap_deg(pi_), wrap_deg(po)
    code = np.zeros(len(ti), dtype=np.int8)
    limit = float(max_zenith_deg) + ZENITH_SLACK_DEG
    code[(ti > limit) | (to > limit)] = 2
    code[(wi[..., 2] <= 0) | (wo[..., 2] <= 0)] = 1
    if reciprocal and design.phi_d_steps % 2 == 0:
        # cell c + Nφd/2 is written as the exact swap of cell c: the symmetry classes pair them
        shape = (design.phi_h_steps, design.theta_h_steps, design.phi_d_steps, design.theta_d_steps)
        half = design.phi_d_steps // 2
        pi4, ti4, po4, to4, code4 = (x.reshape(shape).copy() for x in (pi_, ti, po, to, code))
        pi4[:, :, half:], ti4[:, :, half:] = po4[:, :, :half], to4[:, :, :half]
        po4[:, :, half:], to4[:, :, half:] = pi_.reshape(shape)[:, :, :half], ti.reshape(shape)[:, :, :half]
        code4[:, :, half:] = code4[:, :, :half]
        pi_, ti, po, to, code = (x.ravel() for x in (pi4, ti4, po4, to4, code4))
    return pi_, ti, po, to, code
