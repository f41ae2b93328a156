"""The one run loop: every campaign, whatever its design and scan mode, runs here.

:func:`run_campaign` resolves the campaign's method (:func:`acquisition.methods.method_for`)
and runs it in stages. A design without a stage policy is one stage: its configurations
planned once (:func:`acquisition.planner.make_plan`), made into what the scan runs (a fly
scan's paths: :func:`acquisition.scans.fly.plan_fly`), run to the end. A staged design (the
adaptive one) keeps one growing plan, the stages concatenated, and runs it once per stage
with the scan's runner: each run measures what the journal does not hold yet, with darks and
whites by the cadence (:mod:`acquisition.run.schedule`: a white at the start, by the cadence
and at the end of every stage, which is the start of the next, so no second white there).
Between stages the runner parks the arms, the samples so far are reduced
(:func:`acquisition.reduction.reduce.load_samples`) and the policy decides the next stage.

Journal records of a staged design (``meta``, JSON), written in one transaction before the
stage's first row: the policy's ``stage_key`` for stage NNN (the stage's record), the scan's
own (a fly plan's items, ``fly_plan``), ``plan_order`` and ``plan_summary`` (its
``adaptive`` entry: stages and planned hours so far). When no stage follows, the policy's
``final_key`` holds the fit and the error estimate of all the samples. On resume the recorded
stages are taken as they are (the plan is rebuilt from their records), the unfinished one is
completed, and later ones are decided from the data as an uninterrupted run decides them: the
decision sees the same journal rows either way. A design without stages resumes in the
journal's stored order (and a fly scan with its recorded items).
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

from acquisition.campaign import Campaign
from acquisition.designs.base import StagePolicy
from acquisition.methods import Method, method_for
from acquisition.planner import Plan, check_something_to_measure, make_plan
from acquisition.reduction.reduce import load_samples
from acquisition.run.bench import open_bench
from acquisition.run.folder import (
    RunResult,
    calibrations_in_force,
    open_folder,
    read_calibrations,
    recorded_white,
    resumable_meta,
    run_result,
    runs_so_far,
    software_version,
    white_calibration,
)
from acquisition.run.folder_lock import holding_folder
from acquisition.run.journal import Journal
from acquisition.run.white import check_white_mode
from drivers.rig import RigConfig

log = logging.getLogger(__name__)


@holding_folder  # one runner per folder, held before anything in it is read or written
def run_campaign(campaign: Campaign, rig: RigConfig, folder: str | Path, *, simulate: bool = False,
                 new_run: bool = False, progress: Any = None, clock: Any = None, plan: Plan | None = None,
                 retries: int = 2, calibrations: Any = (), prompt: Any = None) -> RunResult:
    """Plan (unless given: a stop-and-go ``plan`` of a design without stages, to build on),
    open the folder (resume or start), run to the end (module notes).

    ``calibrations``: the calibration files in force (paths): their ids are recorded in every
    row and copies kept in ``DIR/calibrations/<id>.toml``, where ``gonio process`` finds them;
    a white calibration among them is ``white_mode = "calibration"``'s absolute scale.
    ``prompt(action, message)``: the operator's prompt in ``white_mode = "operator"`` (default:
    Enter on the terminal). Returns a :class:`~acquisition.run.folder.RunResult` whose
    ``samples_done`` counts configurations measured (a fly scan's: points, and those its
    committed segments passed through) and ``samples_planned`` those of all stages decided.
    Raises :class:`~acquisition.run.runner.RunInterrupted` or
    :class:`~acquisition.run.runner.RunFault` with a resumable journal; ValueError (one line)
    before anything is written for a campaign that cannot run on this rig.
    """
    in_force = read_calibrations(calibrations)
    white = white_calibration(in_force)
    if campaign.white_mode == "calibration" and not new_run:
        recorded = recorded_white(Path(folder), campaign, rig, simulate)
        if recorded is not None:  # resuming: the scale the run started with carries on
            if white is not None and white.id != recorded.id:
                raise ValueError(f"{folder}: its rows were measured against white calibration {recorded.id}; "
                                 "resume with that one (or without --calibration for it: the run keeps a copy), "
                                 f"not {white.id}")
            white = recorded
    check_white_mode(campaign, rig, simulate, prompt, white)  # refused before anything is written
    method = method_for(campaign)
    folder = Path(folder)
    policy = method.policy
    scan = method.scan
    stages: list = []
    if policy is None:
        plan = plan or make_plan(campaign, rig)
        check_something_to_measure(plan)  # an empty campaign is refused before anything is written
        scan_plan = scan.prepare(campaign, rig, plan)
    else:
        scan.check(campaign, rig)
        stages = _resumable_stages(folder, campaign, rig, simulate, new_run, policy)
        fresh = not stages
        if fresh:  # the pilot needs no data; its record round-trips through JSON as every stage's does
            stages = [_roundtrip(policy, policy.pilot(campaign, rig))]
        scan_plan = policy.build(campaign, rig, stages)
    journal, journal_plan = open_folder(folder, campaign, rig, scan.plan(scan_plan), new_run=new_run, simulate=simulate)
    scan_plan = scan.with_plan(scan_plan, journal_plan)
    if policy is None:
        scan_plan = scan.resumed(journal, scan_plan)
    elif fresh:
        _record(journal, method, scan_plan, stages)
    ids = calibrations_in_force(folder, in_force, white)
    since = runs_so_far(journal)
    taken = 0
    with journal, open_bench(rig, simulate=simulate, clock=clock) as bench:
        while True:
            if policy is not None:
                log.info("%s", policy.describe(stages[-1], scan.plan(scan_plan)))
            runner = scan.runner(scan_plan, bench, journal, retries=retries, progress=progress,
                                 software_version=software_version(), calibration_ids=ids, prompt=prompt, white=white)
            taken += runner.run()
            if policy is None:
                break
            samples = load_samples(folder, white=white)
            stage, final = policy.decide(campaign, rig, samples, stages)
            if stage is None:
                assert final is not None  # decide's contract: the final assessment when no stage follows
                journal.set_meta(policy.final_key,
                                 json.dumps({k: final[k] for k in ("samples", "fit", "error_estimate")}
                                            | {"stages": len(stages)}))
                break
            stages.append(_roundtrip(policy, stage))
            scan_plan = policy.build(campaign, rig, stages)
            _record(journal, method, scan_plan, stages)
        return run_result(folder, journal, taken, scan.done(runner, journal), len(scan.plan(scan_plan)), since)


def read_stages(meta: dict, policy: StagePolicy) -> list:
    """The stages recorded in a journal's meta, in order (a gap is a corrupt journal)."""
    stages: list = []
    while policy.stage_key.format(len(stages)) in meta:
        stages.append(policy.from_record(json.loads(meta[policy.stage_key.format(len(stages))])))
    prefix = policy.stage_key.split("{")[0]
    known = {policy.stage_key.format(i) for i in range(len(stages))}
    extra = [k for k in meta if k.startswith(prefix) and k not in known]
    if extra:
        what = prefix.rstrip("_").replace("_", " ")
        raise ValueError(f"journal: {what} records out of sequence ({sorted(extra)[0]} after {len(stages)} stages); "
                         "the journal is corrupt")
    return stages


def _roundtrip(policy: StagePolicy, stage: Any) -> Any:
    """The stage as its record reads back: a fresh run decides from what a resumed one reads."""
    return policy.from_record(json.loads(json.dumps(stage.to_record())))


def _record(journal: Journal, method: Method, scan_plan: Any, stages: list) -> None:
    """The last stage's record, the scan's own records, the plan's order and summary: one
    transaction, so a resume never finds a record without its plan order."""
    assert method.policy is not None  # only a staged design records stages
    scan, stage = method.scan, stages[-1]
    summary = scan.summary(scan_plan)
    summary["adaptive"] = {"stages": len(stages), "planned_h": sum(s.planned_s for s in stages) / 3600.0,
                           "kinds": [s.kind for s in stages]}
    summary["adaptive"].update(scan.stage_summary())
    entries = [(method.policy.stage_key.format(stage.number), json.dumps(stage.to_record())), *scan.meta(scan_plan),
               ("plan_order", json.dumps([int(g) for g in scan.plan(scan_plan).grid_index])),
               ("plan_summary", json.dumps(summary))]
    journal.set_meta_many(entries)


def _resumable_stages(folder: Path, campaign: Campaign, rig: RigConfig, simulate: bool, new_run: bool,
                      policy: StagePolicy) -> list:
    """The stages recorded in the folder's journal when :func:`acquisition.run.folder.open_folder`
    will resume it (same campaign, rig and mode, no ``new_run``); else none."""
    meta = resumable_meta(folder, campaign, rig, simulate, new_run)
    return read_stages(meta, policy) if meta is not None else []
