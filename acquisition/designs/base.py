"""What every design supplies (:class:`DesignSettings`), and the structural reasons.

A design is the ``[design]`` table's settings object: parsed from the campaign file, it gives
the planner its configurations and the rest of gonio what it needs to know about it, so that
nothing outside the design's module compares kind strings. :mod:`acquisition.methods` pairs
a design with a scan mode into a method (the runner, the stage policy, the study hooks).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, ClassVar, Protocol, Self

if TYPE_CHECKING:
    import numpy as np

    from drivers.config import Table
    from drivers.rig import RigConfig

#: Why a design's configuration is structurally empty, after the rig's reasons in the plan.
STRUCTURAL_REASONS = ("below-horizon", "beyond-zenith-limit")
#: Slack on the zenith limit for a centre computed to lie on it [deg].
ZENITH_SLACK_DEG = 1e-9

#: The matrix resolution ``gonio process`` bins scattered samples into by default.
SCATTERED_MATRIX_RESOLUTION = 16

#: (φi, θi, φo, θo) [deg] of a design's configurations, and the structural code of each (0, or
#: 1 + an index into :data:`STRUCTURAL_REASONS`; None: none is structurally empty).
Configurations = tuple["np.ndarray", "np.ndarray", "np.ndarray", "np.ndarray", "np.ndarray | None"]


@dataclass(frozen=True)
class StudyVariant:
    """How ``gonio tradeoff`` writes a design at one of its settings into a campaign file
    (:mod:`acquisition.study.tradeoff`): the tag of its campaign's name and file, its ``[grid]``
    lines before ``max_zenith_deg`` and its ``[design]`` lines (none: no table)."""

    tag: str
    where: str
    grid: list[str]
    design: list[str]


@dataclass(frozen=True)
class StagePolicy:
    """A staged design's decisions, one set per scan mode (:mod:`acquisition.run.staged` runs
    them; :data:`acquisition.methods.STAGE_POLICIES` pairs them with the scan): its journal
    records ``stage_key.format(n)`` (each stage, before it runs) and ``final_key`` (the
    assessment after the last).

    pilot(campaign, rig) -> stage; from_record(dict) -> stage; build(campaign, rig, stages) ->
    the scan's plan of all stages; decide(campaign, rig, samples, stages) -> (the next stage,
    None), or (None, the final assessment) when no stage follows (built once: the decision's
    own when it needed one); assess(campaign, samples) -> {"samples", "fit", "error_estimate",
    "brdf"};
    study(campaign, rig) -> the decisions simulated on the fast path, or None where only the
    runner simulates them; describe(stage, plan) -> a log line.
    """

    stage_key: str
    final_key: str
    pilot: Callable[[Any, RigConfig], Any]
    from_record: Callable[[dict], Any]
    build: Callable[[Any, RigConfig, list], Any]
    decide: Callable[[Any, RigConfig, Any, list], tuple[Any, dict | None]]
    assess: Callable[[Any, Any], dict]
    study: Callable[[Any, RigConfig], Any]
    describe: Callable[[Any, Any], str]


class DesignSettings(Protocol):
    """A ``[design] kind``'s settings (one module of :mod:`acquisition.designs` each)."""

    @property
    def kind(self) -> str:
        """The ``[design] kind`` it is."""
        ...

    #: Its ``[design]`` keys (besides ``kind``); another design's key beside it is refused.
    KEYS: ClassVar[tuple[str, ...]]
    #: What the refusal of another design's key adds (e.g. "; the uniform design is the [grid]").
    FOREIGN_NOTE: ClassVar[str]
    #: Whether ``[grid]`` places its configurations (the uniform design); else ``[grid]`` may
    #: give ``max_zenith_deg`` only.
    USES_GRID: ClassVar[bool]
    #: The parametrization of the matrix its configurations bin into cell for cell ("standard",
    #: "half-diff"); None: scattered placements, reconstructed from the samples.
    OWN_MATRIX: ClassVar[str | None]
    #: The :class:`~acquisition.study.tradeoff.TradeoffRow` field a trade-off setting's value
    #: goes into ("resolution": R, steps or count; "budget_h").
    STUDY_VALUE: ClassVar[str]

    @classmethod
    def parse(cls, t: Table | None, isotropic: bool, reciprocal: bool) -> Self: ...

    def configurations(self, campaign: Any, rig: RigConfig | None) -> Configurations:
        """The full design's configurations in its order (a staged design's: its first stage's)."""
        ...

    def describe(self) -> str | None:
        """One line for ``gonio plan``; None for the uniform grid (its lines say it)."""
        ...

    def summary(self) -> dict[str, Any] | None:
        """The plan summary's ``design`` entry; None for the uniform grid (as before designs)."""
        ...

    def keys(self, campaign: Any) -> str:
        """The campaign file's keys that decide where it measures, with their values."""
        ...

    def matrix_resolution(self, campaign: Any) -> int | None:
        """The matrix resolution ``gonio process`` bins the samples into by default."""
        ...

    @classmethod
    def study_variant(cls, value: float, isotropic: bool, symmetry: str) -> StudyVariant:
        """The design at trade-off setting ``value`` (``symmetry``: the variant's name)."""
        ...

    @classmethod
    def study_label(cls, value: float) -> str:
        """The setting as the trade-off's lines name it ("R = 6", "half-diff 8 steps", …)."""
        ...

    @classmethod
    def study_point(cls, value: float) -> str:
        """The setting's point on the trade-off figure ("R=6", "N=8", "0.5 h", …)."""
        ...
