"""Sampling designs: where the instrument measures. A design is a campaign option (the
campaign file's ``[design]`` table) that produces the configurations the one planner
(:mod:`acquisition.planner`) plans: symmetry classes, feasibility per reason, motion-time
order and estimate are the planner's, whatever the design.

```toml
[design]
kind = "half-diff"        # or "uniform" (the default: the [grid] of (φ, θ)² cells, as always)
theta_h_steps = 8         # θh cells, uniform in √θh over [0, 90°] (MERL's spacing)
theta_d_steps = 8         # θd cells, uniform over [0, 90°]
phi_d_steps = 8           # φd cells over [0, 360°); even when [symmetry] reciprocal = true
# phi_h_steps = 8         # φh cells over [0, 360°): only, and required, when isotropic = false

[grid]                    # optional with a half-diff design; it may give only the zenith limit
max_zenith_deg = 80.0
```

- ``adaptive`` (:mod:`acquisition.designs.adaptive_stages`): stages decided from the data, within a budget
  of planned hours — a pilot (the retro-reflection line and the specular plane), a
  Cook–Torrance fit of it, placements warped by the fitted lobe, then refinement where the
  data's own leave-one-out error is largest, until ``budget_h`` is planned or the estimate
  reaches ``target_error``. Its keys, with their defaults::

      [design]
      kind = "adaptive"
      budget_h = 1.0              # required: planned hardware hours of all stages together
      # target_error = 0.02       # stop earlier once the data's error estimate is below this
      pilot_steps = 12            # θ values on each pilot line
      # pilot_azimuths = 2        # φi values of the pilot: only, and then optional, when isotropic = false
      first_stage_fraction = 0.4  # share of the budget of the warped stage after the pilot
      stage_fraction = 0.15       # share of the budget of each refinement stage
      lobe_weight = 0.5           # θh density: this much the fitted lobe, the rest uniform in √θh
      prior = "cook-torrance"     # or "none": the reconstruction's prior (a ratio to the fit)

  ``[grid]`` gives at most ``max_zenith_deg``, as for half-diff.
- ``uniform``: the slides' grid, ``[grid]`` resolution R (or the explicit angle lists); no
  other ``[design]`` key.
- ``half-diff``: one configuration at the centre of every half/difference cell of
  :mod:`processing.parametrization`'s "half-diff" grids (Rusinkiewicz 1998; θh cells of
  :class:`~processing.geometry.HemisphereGrid` with ``spacing="sqrt"``, θd and φ cells
  uniform), mapped to (ωi, ωo) by :func:`processing.geometry.half_diff_to_directions`. An
  isotropic sample ([symmetry] isotropic = true) depends on φh not at all, so φh = 0
  suffices and ``phi_h_steps`` is refused; an anisotropic one needs φh sampled too
  (``phi_h_steps`` required). The design's centres need not sit on the matrix's cells:
  ``gonio process`` bins the samples (its matrix resolution defaults to ``theta_h_steps``).
  ``[grid]`` gives at most ``max_zenith_deg`` (default 90°); a resolution or angle lists
  there are refused (the design, not the grid, places the configurations).

The full design, in order: index ``((a·Nθh + b)·Nφd + c)·Nθd + d`` for the φh cell a, θh
cell b, φd cell c, θd cell d (φ major, θ minor on each vector, rows ωh before columns ωd, as
the matrix's k = R·r1 + r2); ``Plan.grid_index`` (and the journal's ``config_index``) is the
position in this list. Cell pairs whose centre has ωi or ωo at or below the horizon, or
beyond the zenith limit, are *structurally empty* (docs/conventions.md): they are in the
full design but left out under ``below-horizon`` or ``beyond-zenith-limit``.

Reciprocity (ωi ↔ ωo) maps φd to φd + 180°: with ``reciprocal = true`` the cell c + Nφd/2
is written as the exact swap of cell c, so the planner's symmetry classes pair them and
measure one (the φd < 180° one where it is feasible) — φd folded to [0°, 180°), the rest
counted under ``symmetry``.
"""

from __future__ import annotations

from dataclasses import dataclass

#: The ``[design] kind`` choices.
DESIGN_KINDS = ("uniform", "half-diff", "adaptive")
#: The keys of ``kind = "half-diff"`` and of ``kind = "adaptive"``.
HALF_DIFF_KEYS = ("theta_h_steps", "theta_d_steps", "phi_d_steps", "phi_h_steps")
ADAPTIVE_KEYS = ("budget_h", "target_error", "pilot_steps", "pilot_azimuths", "first_stage_fraction", "stage_fraction",
                 "lobe_weight", "prior")
#: ``[design] prior`` choices of an adaptive design.
ADAPTIVE_PRIORS = ("cook-torrance", "none")
#: The matrix resolution ``gonio process`` bins an adaptive design's samples into by default.
ADAPTIVE_MATRIX_RESOLUTION = 16
#: Why a design's configuration is structurally empty, after the rig's reasons in the plan.
STRUCTURAL_REASONS = ("below-horizon", "beyond-zenith-limit")
#: Slack on the zenith limit for a centre computed to lie on it [deg].
_ZENITH_SLACK_DEG = 1e-9

_MAX_STEPS = 256


@dataclass(frozen=True)
class Design:
    """A half-diff design's cell counts (module notes); ``phi_h_steps`` is 1 (φh = 0) for an
    isotropic sample."""

    kind: str = "half-diff"
    theta_h_steps: int = 8
    theta_d_steps: int = 8
    phi_d_steps: int = 8
    phi_h_steps: int = 1

    @property
    def size(self) -> int:
        """Configurations in the full design."""
        return self.phi_h_steps * self.theta_h_steps * self.phi_d_steps * self.theta_d_steps

    def describe(self) -> str:
        h = f" × φh {self.phi_h_steps}" if self.phi_h_steps > 1 else ""
        tail = "" if self.phi_h_steps > 1 else " (φh = 0: isotropic)"
        return (f"half-diff cell centres, θh {self.theta_h_steps} (√-spaced){h} × θd {self.theta_d_steps} × "
                f"φd {self.phi_d_steps}{tail}")

    def summary(self) -> dict:
        return {"kind": self.kind, "theta_h_steps": self.theta_h_steps, "theta_d_steps": self.theta_d_steps,
                "phi_d_steps": self.phi_d_steps, "phi_h_steps": self.phi_h_steps}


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

    def describe(self) -> str:
        target = f", or until the estimated error is {self.target_error:.3g}" if self.target_error else ""
        az = f" at {self.pilot_azimuths} φi" if self.pilot_azimuths > 1 else ""
        return (f"adaptive: a pilot of {self.pilot_steps} θ steps{az} (retro-reflection line and specular plane), "
                f"then lobe-warped and refined stages up to {self.budget_h:g} planned h{target}")

    def summary(self) -> dict:
        return {"kind": self.kind, "budget_h": self.budget_h, "target_error": self.target_error,
                "pilot_steps": self.pilot_steps, "pilot_azimuths": self.pilot_azimuths,
                "first_stage_fraction": self.first_stage_fraction, "stage_fraction": self.stage_fraction,
                "lobe_weight": self.lobe_weight, "prior": self.prior}


def _fraction(low_open: bool = True, high: float = 1.0):
    def check(v: float) -> str | None:
        return None if (0 < v if low_open else 0 <= v) and v <= high else \
            f"must lie in {'(' if low_open else '['}0, {high:g}]"
    return check


def _parse_adaptive(t, isotropic: bool) -> AdaptiveDesign:
    """``kind = "adaptive"``'s keys (module notes)."""
    for k in HALF_DIFF_KEYS:
        if t.has(k):
            raise t.error(k, 'applies to kind = "half-diff"; an adaptive design places its configurations from the data')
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


def _steps(v: int) -> str | None:
    return None if 1 <= v <= _MAX_STEPS else f"must lie in [1, {_MAX_STEPS}]"


def parse_design(t, kind: str, isotropic: bool, reciprocal: bool) -> Design | AdaptiveDesign | None:
    """The ``[design]`` table (a :class:`drivers.config.Table`, its ``kind`` already read);
    None for the uniform grid. Errors name the file and the key."""
    if kind == "uniform":
        for k in HALF_DIFF_KEYS:
            if t is not None and t.has(k):
                raise t.error(k, 'applies to kind = "half-diff"; the uniform design is the [grid]')
        for k in ADAPTIVE_KEYS:
            if t is not None and t.has(k):
                raise t.error(k, 'applies to kind = "adaptive"; the uniform design is the [grid]')
        return None
    if kind == "adaptive":
        return _parse_adaptive(t, isotropic)
    for k in ADAPTIVE_KEYS:
        if t.has(k):
            raise t.error(k, f'applies to kind = "adaptive", not kind = "{kind}"')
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
            raise t.error("phi_h_steps", "is required: the sample is not isotropic ([symmetry] isotropic = false), so "
                                         "φh is sampled too")
        ph = t.get("phi_h_steps", int, check=_steps)
    return Design(kind, th, td, pd, ph)


def half_diff_cell_angles(design: Design):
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


def half_diff_configurations(design: Design, max_zenith_deg: float = 90.0, reciprocal: bool = False):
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
    limit = float(max_zenith_deg) + _ZENITH_SLACK_DEG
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


def matrix_resolution(campaign_toml: dict) -> int | None:
    """The default matrix resolution R of ``gonio process`` for a campaign file's table:
    the [grid] resolution, or a half-diff design's ``theta_h_steps`` (its θh cells become the
    matrix's); None for explicit angle lists."""
    design = campaign_toml.get("design", {})
    if design.get("kind", "uniform") == "half-diff":
        return design.get("theta_h_steps")
    if design.get("kind", "uniform") == "adaptive":  # scattered samples: binned at a fixed resolution
        return ADAPTIVE_MATRIX_RESOLUTION
    return campaign_toml.get("grid", {}).get("resolution")

