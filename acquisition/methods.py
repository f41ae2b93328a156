"""Methods: a campaign's design paired with its scan mode, resolved once from the parsed
campaign (:func:`method_for`), in the way colour-science keeps its method mappings.

A :class:`Method` answers what the rest of gonio used to work out for itself from kind and
mode strings: the stage policy (None: the design's configurations are planned once; the
adaptive design: a pilot, then stages decided from the data), the scan (how a plan becomes
what the runner runs, which runner, what it records), the reconstruction ``gonio process``
uses by default, the default matrix resolution and the study hooks of ``gonio tradeoff``.

``METHODS`` holds every (design kind, scan mode) pair: every design composes with every scan
mode (a staged design has a policy per scan mode). Adding a design is its module in
:mod:`acquisition.designs` (its settings class) plus its entry in :data:`STAGE_POLICIES`
when it is staged; adding a scan mode is a :class:`ScanMode` in :data:`SCAN_MODES`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, ClassVar, Protocol

from acquisition.designs import DESIGNS
from acquisition.designs.adaptive_fly_model import ADAPTIVE_FLY_STAGES
from acquisition.designs.adaptive_stages import ADAPTIVE_STAGES
from acquisition.designs.base import StagePolicy
from acquisition.planner import check_something_to_measure, make_plan
from acquisition.run.journal import FLY_PLAN_META
from acquisition.run.runner import Runner
from acquisition.scans.fly import FlyPlan, check_fly_detector, fly_in_journal, path_ids, plan_fly

if TYPE_CHECKING:
    import numpy as np

    from acquisition.campaign import Campaign
    from acquisition.planner import Plan
    from acquisition.run.journal import Journal
    from drivers.rig import RigConfig

__all__ = ["Method", "ScanMode", "StagePolicy", "METHODS", "SCAN_MODES", "STAGE_POLICIES", "method_for"]


class ScanMode(Protocol):
    """How the arms measure: a plan made into what the runner runs (its *scan plan*), the
    runner, and what the journal records of it."""

    @property
    def mode(self) -> str:
        """The ``[scan] mode`` it is."""
        ...

    def check(self, campaign: Campaign, rig: RigConfig) -> None:
        """Refuse, before anything is written, a rig this scan cannot measure with."""

    def prepare(self, campaign: Campaign, rig: RigConfig, plan: Plan) -> Any:
        """The scan plan of a design's (stop-and-go) plan; refusals before anything is written."""

    def plan(self, scan_plan: Any) -> Plan:
        """The stop-and-go plan the journal records (its estimate the scan's)."""

    def with_plan(self, scan_plan: Any, plan: Plan) -> Any:
        """The scan plan on ``plan`` (the folder's, in the journal's order)."""

    def resumed(self, journal: Journal, scan_plan: Any) -> Any:
        """The scan plan a resumed journal recorded (or this one, recorded now)."""

    def runner(self, scan_plan: Any, bench: Any, journal: Journal, **kwargs: Any) -> Runner: ...

    def done(self, runner: Runner, journal: Journal) -> int:
        """Configurations measured so far."""

    def summary(self, scan_plan: Any) -> dict: ...

    def meta(self, scan_plan: Any) -> list[tuple[str, str]]:
        """Journal meta entries recorded with each stage of a staged design."""

    def stage_summary(self) -> dict:
        """What a staged design's plan summary adds for this scan (its ``adaptive`` entry)."""

    def groups(self, samples: Any) -> np.ndarray | None:
        """Held out together in an error estimate: a fly scan's paths (None: each sample)."""

    def measurements(self, scan_plan: Any) -> int:
        """Readings of the scan plan (a stop-and-go plan's configurations)."""

    def estimate(self, scan_plan: Any) -> dict[str, float]:
        """The planner's estimate of the scan plan."""

    #: Whether it measures at the configurations themselves (a fly scan: along paths through them).
    points: ClassVar[bool]
    #: Whether the fast study path (acquisition.study.fast_study) simulates it; else the runner.
    fast: ClassVar[bool]
    #: What a trade-off's lines add to a setting's name ("", ", fly scan").
    study_suffix: ClassVar[str]


@dataclass(frozen=True)
class StopAndGo:
    """Move, settle, read at every configuration: the plan is what the runner runs."""

    mode: str = "stop-and-go"

    def check(self, campaign: Campaign, rig: RigConfig) -> None:
        return None

    def prepare(self, campaign: Campaign, rig: RigConfig, plan: Plan) -> Plan:
        return plan

    def plan(self, scan_plan: Plan) -> Plan:
        return scan_plan

    def with_plan(self, scan_plan: Plan, plan: Plan) -> Plan:
        return plan

    def resumed(self, journal: Journal, scan_plan: Plan) -> Plan:
        return scan_plan

    def runner(self, scan_plan: Plan, bench: Any, journal: Journal, **kwargs: Any) -> Runner:
        return Runner(scan_plan, bench, journal, **kwargs)

    def done(self, runner: Runner, journal: Journal) -> int:
        return journal.count("sample")

    def summary(self, scan_plan: Plan) -> dict:
        return scan_plan.summary()

    def meta(self, scan_plan: Plan) -> list[tuple[str, str]]:
        return []

    def stage_summary(self) -> dict:
        return {}  # a stop-and-go summary as it was before scan modes

    def groups(self, samples: Any) -> np.ndarray | None:
        return None

    def measurements(self, scan_plan: Plan) -> int:
        return len(scan_plan)

    def estimate(self, scan_plan: Plan) -> dict[str, float]:
        return scan_plan.estimate

    points: ClassVar[bool] = True
    fast: ClassVar[bool] = True
    study_suffix: ClassVar[str] = ""


@dataclass(frozen=True)
class Fly:
    """Move along paths while the detector streams (:mod:`acquisition.scans.fly`)."""

    mode: str = "fly"

    def check(self, campaign: Campaign, rig: RigConfig) -> None:
        check_fly_detector(campaign, rig)

    def prepare(self, campaign: Campaign, rig: RigConfig, plan: Plan) -> FlyPlan:
        return plan_fly(campaign, rig, plan)  # refusals (cameras, no streaming) before anything is written

    def plan(self, scan_plan: FlyPlan) -> Plan:
        return replace(scan_plan.plan, estimate=scan_plan.estimate)

    def with_plan(self, scan_plan: FlyPlan, plan: Plan) -> FlyPlan:
        return replace(scan_plan, plan=plan)

    def resumed(self, journal: Journal, scan_plan: FlyPlan) -> FlyPlan:
        return fly_in_journal(journal, scan_plan)

    def runner(self, scan_plan: FlyPlan, bench: Any, journal: Journal, **kwargs: Any) -> Runner:
        return Runner(scan_plan.plan, bench, journal, fly=scan_plan, **kwargs)

    def done(self, runner: Runner, journal: Journal) -> int:
        return runner.configurations_done()

    def summary(self, scan_plan: FlyPlan) -> dict:
        return scan_plan.summary()

    def meta(self, scan_plan: FlyPlan) -> list[tuple[str, str]]:
        return [(FLY_PLAN_META, json.dumps(scan_plan.to_json()))]

    def stage_summary(self) -> dict:
        return {"scan": self.mode}

    def groups(self, samples: Any) -> np.ndarray | None:
        return path_ids(samples)

    def measurements(self, scan_plan: FlyPlan) -> int:
        return scan_plan.readings + len(scan_plan.points)

    def estimate(self, scan_plan: FlyPlan) -> dict[str, float]:
        return scan_plan.estimate

    points: ClassVar[bool] = False
    fast: ClassVar[bool] = False  # one journal transaction per segment: the fly runner itself is fast enough
    study_suffix: ClassVar[str] = ", fly scan"


#: ``[scan] mode`` -> how it measures.
SCAN_MODES: dict[str, ScanMode] = {"stop-and-go": StopAndGo(), "fly": Fly()}
#: (design kind, scan mode) -> the stage policy of a staged design.
STAGE_POLICIES: dict[tuple[str, str], StagePolicy] = {
    ("adaptive", "stop-and-go"): ADAPTIVE_STAGES,
    ("adaptive", "fly"): ADAPTIVE_FLY_STAGES,
}


@dataclass(frozen=True)
class Method:
    """A design with a scan mode (module notes)."""

    design: str
    scan: ScanMode
    policy: StagePolicy | None

    @property
    def staged(self) -> bool:
        """Whether stages are decided from the data as the campaign runs."""
        return self.policy is not None

    @property
    def reconstruction(self) -> str:
        """``gonio process``'s default: "binned" into the design's own matrix when its
        configurations are that matrix's cells and they are measured as points; else the
        reconstruction from scattered samples ("scattered")."""
        own = DESIGNS[self.design].OWN_MATRIX
        return "binned" if own is not None and self.scan.points else "scattered"

    def matrix_resolution(self, campaign: Campaign) -> int | None:
        """The matrix resolution ``gonio process`` bins the samples into by default (the
        design's: a grid's R, a half-diff design's θh steps, a fixed one for scattered samples;
        None for explicit angle lists)."""
        return campaign.design.matrix_resolution(campaign)

    def first_plan(self, campaign: Campaign, rig: RigConfig) -> Any:
        """What runs first, before any data: the design's plan as the scan measures it, or a
        staged design's first stage (refusals before anything is written)."""
        if self.policy is not None:
            self.scan.check(campaign, rig)
            return self.policy.build(campaign, rig, [self.policy.pilot(campaign, rig)])
        plan = make_plan(campaign, rig)
        check_something_to_measure(plan)
        return self.scan.prepare(campaign, rig, plan)

    def reconstruct(self, campaign: Campaign, samples: Any) -> Any | None:
        """A staged design's own reconstruction of all the samples (the one its decisions
        saw), or None: the generic one from scattered samples."""
        return None if self.policy is None else self.policy.assess(campaign, samples)["brdf"]


#: Every (design kind, scan mode).
METHODS: dict[tuple[str, str], Method] = {
    (design, mode): Method(design, scan, STAGE_POLICIES.get((design, mode)))
    for design in DESIGNS for mode, scan in SCAN_MODES.items()
}


def method_for(campaign: Campaign) -> Method:
    """The campaign's method: its design kind with its scan mode."""
    return METHODS[(campaign.design.kind, campaign.scan.mode)]
