"""The random design: ``count`` configurations with ωi and ωo each uniform in solid angle over
the hemisphere cap up to the zenith limit — the Monte-Carlo baseline a placement has to beat.

```toml
[design]
kind = "random"
count = 2000              # configurations drawn (the planner leaves out what the rig cannot reach)
```

cos θ is uniform in [cos θmax, 1] and φ in [0°, 360°), for ωi and ωo independently, drawn from
the campaign's ``seed`` (the same campaign draws the same configurations). For an isotropic
sample only φo − φi matters, so φi = 0. Nothing drawn is structurally empty; the rig's
reasons (occlusion, joint limits, collision) apply as to any design. The samples are scattered,
so ``gonio process`` reconstructs from them (its binned matrix: :data:`SCATTERED_MATRIX_RESOLUTION`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

from .base import SCATTERED_MATRIX_RESOLUTION, StudyVariant

if TYPE_CHECKING:
    from drivers.config import Table
    from drivers.rig import RigConfig

    from .base import Configurations

#: The keys of ``kind = "random"``.
RANDOM_KEYS = ("count",)
#: Configurations a random design may draw.
MAX_COUNT = 10_000_000


@dataclass(frozen=True)
class RandomDesign:
    """``count`` configurations uniform in solid angle (module notes)."""

    kind: str = "random"
    count: int = 1000

    KEYS: ClassVar[tuple[str, ...]] = RANDOM_KEYS
    FOREIGN_NOTE: ClassVar[str] = ', not kind = "random"'
    USES_GRID: ClassVar[bool] = False
    OWN_MATRIX: ClassVar[str | None] = None
    STUDY_VALUE: ClassVar[str] = "resolution"

    @classmethod
    def parse(cls, t: Table | None, isotropic: bool, reciprocal: bool) -> RandomDesign:
        assert t is not None  # kind = "random" was read from the table
        count = t.get("count", int, check=lambda v: None if 1 <= v <= MAX_COUNT else f"must lie in [1, {MAX_COUNT:,}]")
        return cls("random", count)

    def configurations(self, campaign: Any, rig: RigConfig | None) -> Configurations:
        import numpy as np

        from drivers.kinematics import wrap_deg

        rng = np.random.default_rng([campaign.seed, self.count])
        cos_min = np.cos(np.radians(campaign.grid.max_zenith_deg))
        u = rng.random((4, self.count))
        theta_i, theta_o = (np.degrees(np.arccos(1.0 - u[k] * (1.0 - cos_min))) for k in (0, 2))
        phi_i = np.zeros(self.count) if campaign.isotropic else 360.0 * u[1]
        phi_o = phi_i + 360.0 * u[3]
        return wrap_deg(phi_i), theta_i, wrap_deg(phi_o), theta_o, None

    def describe(self) -> str | None:
        return f"random: {self.count:,} configurations, ωi and ωo uniform in solid angle"

    def summary(self) -> dict[str, Any] | None:
        return {"kind": self.kind, "count": self.count}

    def keys(self, campaign: Any) -> str:
        return f"[design] count = {self.count} with [grid] max_zenith_deg = {campaign.grid.max_zenith_deg:g}"

    def matrix_resolution(self, campaign: Any) -> int | None:
        return SCATTERED_MATRIX_RESOLUTION

    @classmethod
    def study_variant(cls, value: float, isotropic: bool, symmetry: str) -> StudyVariant:
        n = int(value)
        return StudyVariant(f"random{n}-{symmetry}", f"random {n}", [], ['kind = "random"', f"count = {n}"])

    @classmethod
    def study_label(cls, value: float) -> str:
        return f"random, {int(value):,} configurations"

    @classmethod
    def study_point(cls, value: float) -> str:
        return f"n={int(value)}"
