"""The adaptive design's settings and its pilot: ``[design] kind = "adaptive"`` (module
notes of :mod:`acquisition.designs`); its stages are :mod:`acquisition.designs.adaptive_stages`'s,
decided from the data."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, ClassVar

from .base import SCATTERED_MATRIX_RESOLUTION, StudyVariant

if TYPE_CHECKING:
    from drivers.config import Table
    from drivers.rig import RigConfig

    from .base import Configurations

#: The keys of ``kind = "adaptive"``.
ADAPTIVE_KEYS = ("budget_h", "target_error", "pilot_steps", "pilot_azimuths", "first_stage_fraction", "stage_fraction",
                 "lobe_weight", "prior")
#: ``[design] prior`` choices of an adaptive design.
ADAPTIVE_PRIORS = ("cook-torrance", "none")
#: The matrix resolution ``gonio process`` bins an adaptive design's samples into by default.
ADAPTIVE_MATRIX_RESOLUTION = SCATTERED_MATRIX_RESOLUTION
#: The retro-reflection line's detector is this much beyond the rig's minimum separation [deg].
RETRO_MARGIN_DEG = 1.0


@dataclass(frozen=True)
class AdaptiveDesign:
    """An adaptive design's settings (module notes; :mod:`acquisition.designs.adaptive_stages` runs it).

    ``budget_h`` bounds the planned hours of all stages together (the planner's estimate of
    each stage); ``target_error`` (None: none) stops earlier once the data's own error
    estimate is below it. ``pilot_azimuths`` is 1 (φi = 0) for an isotropic sample.
    """

    kind: str = "adaptive"
    budget_h: float = 1.0
    target_error: float | None = None
    pilot_steps: int = 12
    pilot_azimuths: int = 1
    first_stage_fraction: float = 0.4
    stage_fraction: float = 0.15
    lobe_weight: float = 0.5
    prior: str = "cook-torrance"

    KEYS: ClassVar[tuple[str, ...]] = ADAPTIVE_KEYS
    FOREIGN_NOTE: ClassVar[str] = "; an adaptive design places its configurations from the data"
    USES_GRID: ClassVar[bool] = False
    OWN_MATRIX: ClassVar[str | None] = None
    STUDY_VALUE: ClassVar[str] = "budget_h"

    @classmethod
    def parse(cls, t: Table | None, isotropic: bool, reciprocal: bool) -> AdaptiveDesign:
        assert t is not None  # kind = "adaptive" was read from the table
        return _parse_adaptive(t, isotropic)

    def configurations(self, campaign: Any, rig: RigConfig | None) -> Configurations:
        """The pilot's (:func:`pilot_configurations`: they depend on the rig's separation and
        zenith limit); the later stages are decided from the data."""
        if rig is None:
            raise ValueError(f"{campaign.path}: an adaptive design's pilot depends on the rig; plan it with the rig")
        return pilot_configurations(campaign, rig)

    def keys(self, campaign: Any) -> str:
        return (f"[design] pilot_steps = {self.pilot_steps} "
                f"with [grid] max_zenith_deg = {campaign.grid.max_zenith_deg:g}")

    def matrix_resolution(self, campaign: Any) -> int | None:
        """:data:`ADAPTIVE_MATRIX_RESOLUTION`: scattered samples, binned at a fixed resolution."""
        return ADAPTIVE_MATRIX_RESOLUTION

    @classmethod
    def study_variant(cls, value: float, isotropic: bool, symmetry: str) -> StudyVariant:
        """A budget of ``value`` hours, the campaign's declared symmetry."""
        return StudyVariant(f"adaptive-{value:g}h", f"adaptive {value:g} h", [],
                            ['kind = "adaptive"', f"budget_h = {value!r}"])

    @classmethod
    def study_label(cls, value: float) -> str:
        return f"adaptive, budget {value:g} h"

    @classmethod
    def study_point(cls, value: float) -> str:
        from processing.report import fmt

        return f"{fmt(value)} h"

    def describe(self) -> str | None:
        target = f", or until the estimated error is {self.target_error:.3g}" if self.target_error else ""
        az = f" at {self.pilot_azimuths} φi" if self.pilot_azimuths > 1 else ""
        return (f"adaptive: a pilot of {self.pilot_steps} θ steps{az} (retro-reflection line and specular plane), "
                f"then lobe-warped and refined stages up to {self.budget_h:g} planned h{target}")

    def summary(self) -> dict[str, Any] | None:
        return {"kind": self.kind, "budget_h": self.budget_h, "target_error": self.target_error,
                "pilot_steps": self.pilot_steps, "pilot_azimuths": self.pilot_azimuths,
                "first_stage_fraction": self.first_stage_fraction, "stage_fraction": self.stage_fraction,
                "lobe_weight": self.lobe_weight, "prior": self.prior}


def _fraction(low_open: bool = True, high: float = 1.0) -> Callable[[float], str | None]:
    def check(v: float) -> str | None:
        return None if (0 < v if low_open else 0 <= v) and v <= high else \
            f"must lie in {'(' if low_open else '['}0, {high:g}]"
    return check


def _parse_adaptive(t: Table, isotropic: bool) -> AdaptiveDesign:
    """``kind = "adaptive"``'s keys (module notes)."""
    budget = t.get("budget_h", float, check=lambda v: None if 0 < v <= 1000 else "must lie in (0, 1000] hours")
    target = t.get("target_error", float, None, check=lambda v: None if 0 < v < 1 else "must lie in (0, 1) "
                                                                                      "(a relative error, e.g. 0.02)")
    pilot = t.get("pilot_steps", int, 12, check=lambda v: None if 3 <= v <= 64 else "must lie in [3, 64]")
    if isotropic:
        if t.has("pilot_azimuths"):
            raise t.error("pilot_azimuths", "applies to anisotropic samples; with [symmetry] isotropic = true the "
                                            "pilot is at φi = 0")
        az = 1
    else:
        az = t.get("pilot_azimuths", int, 2, check=lambda v: None if 1 <= v <= 36 else "must lie in [1, 36]")
    first = t.get("first_stage_fraction", float, 0.4, check=_fraction())
    stage = t.get("stage_fraction", float, 0.15, check=_fraction())
    lobe = t.get("lobe_weight", float, 0.5, check=_fraction(low_open=False, high=0.99))
    prior = t.get("prior", str, "cook-torrance", choices=ADAPTIVE_PRIORS)
    return AdaptiveDesign("adaptive", budget, target, pilot, az, first, stage, lobe, prior)


def zenith_limit(campaign: Any, rig: RigConfig) -> float:
    """The lower of the campaign's and the rig's zenith limits [deg]."""
    return float(min(campaign.grid.max_zenith_deg, rig.geometry.max_zenith_deg))


def pilot_configurations(campaign: Any, rig: RigConfig) -> Configurations:
    """(φi, θi, φo, θo) [deg] of the pilot (module notes) and None for the structural codes
    (every pilot configuration lies above the horizon; the rig's reasons apply)."""
    d = campaign.design
    zmax = zenith_limit(campaign, rig)
    import numpy as np

    from drivers.kinematics import wrap_deg

    t = np.linspace(0.0, zmax, d.pilot_steps)
    sep = float(rig.geometry.min_separation_deg) + RETRO_MARGIN_DEG
    # the detector sep beside the light in the plane of incidence: above it where that fits
    # under the limit, else below it — past the pole (t < sep) on the other side, φ + 180°,
    # never a negative zenith; where neither fits (a limit under the separation) no retro point
    above = t + sep <= zmax
    retro_o = np.where(above, t + sep, np.abs(t - sep))
    retro_flip = np.where(above | (t >= sep), 0.0, 180.0)
    fits = retro_o <= zmax
    ti, to = (a.ravel() for a in np.meshgrid(t, t, indexing="ij"))
    azimuths = np.arange(d.pilot_azimuths) * 180.0 / d.pilot_azimuths
    parts = []
    for phi in azimuths:
        parts.append((np.full(fits.sum(), phi), t[fits], phi + retro_flip[fits], retro_o[fits]))
        parts.append((np.full(len(ti), phi), ti, np.full(len(ti), phi + 180.0), to))
    p_i, t_i, p_o, t_o = (np.concatenate([p[k] for p in parts]) for k in range(4))
    return wrap_deg(p_i), t_i, wrap_deg(p_o), t_o, None
