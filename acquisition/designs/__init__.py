"""Sampling designs: where the instrument measures. A design is a campaign option (the
campaign file's ``[design]`` table) that produces the configurations the one planner
(:mod:`acquisition.planner`) plans: symmetry classes, feasibility per reason, motion-time
order and estimate are the planner's, whatever the design.

One module a design (:data:`DESIGNS`, in the way colour-science keeps its method mappings):
its settings class (:class:`acquisition.designs.base.DesignSettings`: its keys, its parser,
its configurations, its description, its default matrix resolution) — the campaign file, the
planner and the products ask it instead of comparing kind strings. What runs it (a stage
policy, the study hooks) is its entry in :mod:`acquisition.methods`.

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
- ``random`` (:mod:`acquisition.designs.random_uniform`): ``count`` configurations with ωi and
  ωo each uniform in solid angle up to the zenith limit, drawn from the campaign's seed — the
  Monte-Carlo baseline; ``[grid]`` gives at most ``max_zenith_deg``.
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

from typing import TYPE_CHECKING

from .adaptive import ADAPTIVE_KEYS, ADAPTIVE_MATRIX_RESOLUTION, ADAPTIVE_PRIORS, AdaptiveDesign
from .base import STRUCTURAL_REASONS, DesignSettings
from .half_diff import HALF_DIFF_KEYS, HalfDiffDesign, half_diff_cell_angles, half_diff_configurations
from .random_uniform import RandomDesign
from .uniform import UniformDesign

if TYPE_CHECKING:
    from drivers.config import Table

__all__ = ["DESIGNS", "DESIGN_KINDS", "DESIGN_KEYS", "STRUCTURAL_REASONS", "DesignSettings", "UniformDesign",
           "HalfDiffDesign", "AdaptiveDesign", "RandomDesign", "HALF_DIFF_KEYS", "ADAPTIVE_KEYS", "ADAPTIVE_PRIORS",
           "ADAPTIVE_MATRIX_RESOLUTION", "half_diff_cell_angles", "half_diff_configurations", "parse_design"]

#: ``[design] kind`` -> its settings class.
DESIGNS: dict[str, type[DesignSettings]] = {
    "uniform": UniformDesign,
    "half-diff": HalfDiffDesign,
    "adaptive": AdaptiveDesign,
    "random": RandomDesign,
}
#: The ``[design] kind`` choices.
DESIGN_KINDS = tuple(DESIGNS)
#: Every key of ``[design]`` (``kind`` and each design's own).
DESIGN_KEYS = ("kind",) + tuple(dict.fromkeys(k for d in DESIGNS.values() for k in d.KEYS))


def parse_design(t: Table | None, kind: str, isotropic: bool, reciprocal: bool) -> DesignSettings:
    """The ``[design]`` table (a :class:`drivers.config.Table`, its ``kind`` already read;
    None: no table, the uniform grid): another design's key is refused first, naming the
    design it belongs to. Errors name the file and the key."""
    settings = DESIGNS[kind]
    if t is not None:
        for owner, other in DESIGNS.items():
            for k in other.KEYS:
                if owner != kind and k not in settings.KEYS and t.has(k):
                    raise t.error(k, f'applies to kind = "{owner}"{settings.FOREIGN_NOTE}')
    return settings.parse(t, isotropic, reciprocal)
