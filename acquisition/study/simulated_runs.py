"""Studies on the runner itself: a campaign run simulated into a folder and reduced, for what
the fast path (:mod:`acquisition.study.fast_study`) does not cover — a fly scan's segments
(one journal transaction each: the runner is fast enough), a staged design's stages flown,
rigs with cameras, changers or collision boxes. The schedule (references at stage
boundaries, the white cadence, the moves between stages) is a real simulated run's."""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from acquisition.campaign import Campaign
from acquisition.designs.adaptive_stages import AdaptiveStudy
from acquisition.methods import method_for
from acquisition.planner import Plan
from acquisition.reduction.reduce import CampaignSamples, load_samples
from acquisition.run.journal import Journal
from acquisition.run.staged import read_stages, run_campaign
from drivers.rig import RigConfig


@dataclass(frozen=True)
class SimulatedRun:
    """The samples of a simulated run (angles [deg], ``brdf`` f_r, sigma, valid) and its
    simulated hardware seconds."""

    phi_i: np.ndarray
    theta_i: np.ndarray
    phi_o: np.ndarray
    theta_o: np.ndarray
    brdf: Any
    isotropic: bool
    reciprocal: bool
    hardware_s: float


def simulated_run(campaign: Campaign, rig: RigConfig, folder: Path,
                  plan: Plan | None = None) -> tuple[CampaignSamples, float]:
    """(samples, hardware seconds) of ``campaign`` run simulated into ``folder`` (on the
    stop-and-go ``plan`` when given) and reduced by load_samples."""
    result = run_campaign(campaign, rig, folder, simulate=True, plan=plan)
    return load_samples(result.folder), float(result.hardware_s)


def staged_study(campaign: Campaign, rig: RigConfig, folder: str | Path | None = None) -> AdaptiveStudy:
    """A staged design's campaign simulated by the runner into ``folder`` (default: a
    temporary folder, removed): its samples, the planned hours of its stages, the stages and
    the final assessment, as an :class:`~acquisition.designs.adaptive_stages.AdaptiveStudy`
    (``run`` the samples with ``hardware_s``)."""
    policy = method_for(campaign).policy
    if policy is None:
        raise ValueError(f"{campaign.path}: design.kind: {campaign.design.kind!r} has no stages to study")

    def study(where: Path) -> AdaptiveStudy:
        result = run_campaign(campaign, rig, where, simulate=True, new_run=True)
        with Journal.open(where) as j:
            stages = read_stages(j.meta(), policy)
        s = load_samples(where)
        final = policy.assess(campaign, s)
        run = SimulatedRun(s.phi_i, s.theta_i, s.phi_o, s.theta_o, s.brdf, s.isotropic, s.reciprocal,
                           float(result.hardware_s))
        hours = sum(st.planned_s for st in stages) / 3600.0
        return AdaptiveStudy(run, hours, tuple(stages), final["brdf"], final["fit"], final["error_estimate"])

    if folder is not None:
        return study(Path(folder))
    with tempfile.TemporaryDirectory() as tmp:
        return study(Path(tmp) / "staged")
