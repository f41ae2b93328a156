"""The uniform design: the slides' grid of (φ, θ)² cell pairs (``[grid] resolution`` R, all
R⁴ of them), or every combination of explicit angle lists; no ``[design]`` key of its own."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

if TYPE_CHECKING:
    from drivers.config import Table
    from drivers.rig import RigConfig

    from .base import Configurations

from .base import StudyVariant


@dataclass(frozen=True)
class UniformDesign:
    """The uniform grid (the campaign's ``[grid]``)."""

    kind: str = "uniform"

    KEYS: ClassVar[tuple[str, ...]] = ()
    FOREIGN_NOTE: ClassVar[str] = "; the uniform design is the [grid]"
    USES_GRID: ClassVar[bool] = True
    OWN_MATRIX: ClassVar[str | None] = "standard"
    STUDY_VALUE: ClassVar[str] = "resolution"

    @classmethod
    def parse(cls, t: Table | None, isotropic: bool, reciprocal: bool) -> UniformDesign:
        return cls()

    def configurations(self, campaign: Any, rig: RigConfig | None) -> Configurations:
        """(φi, θi, φo, θo) [deg] of the whole grid, in lexicographic (naive) order."""
        import numpy as np

        from drivers.kinematics import wrap_deg
        from processing.geometry import HemisphereGrid

        g = campaign.grid
        if g.resolution is not None:  # not g.explicit
            cells = HemisphereGrid(g.resolution, np.radians(g.max_zenith_deg))
            phi, theta = (np.degrees(a) for a in cells.angles())
            k, l = np.divmod(np.arange(cells.size**2), cells.size)  # rows ωi (k), columns ωo (l)
            return wrap_deg(phi[k]), theta[k], wrap_deg(phi[l]), theta[l], None
        mesh = np.meshgrid(g.phi_i_deg, g.theta_i_deg, g.phi_o_deg, g.theta_o_deg, indexing="ij")
        p_i, t_i, p_o, t_o = (m.ravel() for m in mesh)
        return wrap_deg(p_i), t_i, wrap_deg(p_o), t_o, None

    def describe(self) -> str | None:
        return None

    def summary(self) -> dict[str, Any] | None:
        return None

    def keys(self, campaign: Any) -> str:
        g = campaign.grid
        if g.explicit:
            return "[grid] theta_i_deg, phi_i_deg, theta_o_deg, phi_o_deg"
        return f"[grid] resolution = {g.resolution}, max_zenith_deg = {g.max_zenith_deg:g}"

    def matrix_resolution(self, campaign: Any) -> int | None:
        """The [grid] resolution (None for explicit angle lists)."""
        resolution: int | None = campaign.grid.resolution
        return resolution

    @classmethod
    def study_variant(cls, value: float, isotropic: bool, symmetry: str) -> StudyVariant:
        R = int(value)
        return StudyVariant(f"R{R}-{symmetry}", f"R={R}", [f"resolution = {R}"], [])

    @classmethod
    def study_label(cls, value: float) -> str:
        return f"R = {int(value)}"

    @classmethod
    def study_point(cls, value: float) -> str:
        return f"R={int(value)}"
