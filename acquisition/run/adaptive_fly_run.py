"""An adaptive fly campaign on the bench: stage after stage through the fly runner on one
growing fly plan, every stage journalled before it flies, so a resumed campaign decides the same.

:func:`run_adaptive_fly` (called by :func:`acquisition.run.folder.run_campaign` for ``[design]
kind = "adaptive"`` with ``[scan] mode = "fly"``) keeps one fly plan — the stages' stop-and-go
configurations concatenated (indices unique across stages) and their fly items in stage
order, ordinals shifted (:func:`acquisition.designs.adaptive_fly.build_fly_plan`) — and runs it with
:class:`acquisition.run.fly_runner.FlyRunner` once per stage. The fly runner counts the items
done from the journal's rows (items commit in order), so a runner on the grown plan flies
only the new stage's items; its references follow the fly runner's schedule over the whole
plan (a dark by ``dark_every`` configurations, a white at the start, by the cadence and at
the end of each stage, which is the start of the next: no second white there). Between
stages the arms park, the samples so far are reduced (:func:`acquisition.reduction.reduce.load_samples`)
and :func:`acquisition.designs.adaptive_fly.next_fly_stage` decides.

Journal records (``meta``, JSON), written in one transaction before the stage's first row:
``adaptive_fly_stage_NNN`` (:meth:`acquisition.designs.adaptive_fly.FlyStage.to_record`: the sweeps,
the configurations, the stage's fly items, planned seconds, the fit and error estimate that
placed it), ``fly_plan`` (the grown plan's items, :meth:`acquisition.scans.fly.FlyPlan.to_json`),
``plan_order`` and ``plan_summary`` (its ``adaptive`` entry: stages and planned hours). When
no stage follows, ``adaptive_fly_final`` holds the fit and the error estimate of all samples.
On resume the recorded stages are taken as they are (their items as recorded), the
unfinished one is completed, and later ones decided from the same journal rows an
uninterrupted run would have seen.
"""

from __future__ import annotations

import json
import logging
from dataclasses import replace
from pathlib import Path

from acquisition.designs.adaptive_fly import FINAL_KEY, STAGE_KEY
from acquisition.run.folder_lock import holding_folder

log = logging.getLogger("acquisition.designs.adaptive_fly")


def read_fly_stages(meta: dict) -> list:
    """The stages recorded in a journal's meta, in order (a gap is a corrupt journal)."""
    from acquisition.designs.adaptive_fly import FlyStage

    stages: list[FlyStage] = []
    while STAGE_KEY.format(len(stages)) in meta:
        stages.append(FlyStage.from_record(json.loads(meta[STAGE_KEY.format(len(stages))])))
    known = {STAGE_KEY.format(i) for i in range(len(stages))}
    extra = [k for k in meta if k.startswith("adaptive_fly_stage_") and k not in known]
    if extra:
        raise ValueError(f"journal: adaptive fly stage records out of sequence ({sorted(extra)[0]} after "
                         f"{len(stages)} stages); the journal is corrupt")
    return stages


def _record(journal, fly, stage, stages) -> None:
    """The stage's record, the grown fly plan, its order and summary: one transaction."""
    from acquisition.run.journal import FLY_PLAN_META

    summary = fly.summary()
    summary["adaptive"] = {"stages": len(stages), "planned_h": sum(s.planned_s for s in stages) / 3600.0,
                           "kinds": [s.kind for s in stages], "scan": "fly"}
    entries = [(STAGE_KEY.format(stage.number), json.dumps(stage.to_record())),
               (FLY_PLAN_META, json.dumps(fly.to_json())),
               ("plan_order", json.dumps([int(g) for g in fly.plan.grid_index])), ("plan_summary", json.dumps(summary))]
    journal.set_meta_many(entries)  # one transaction: a resume never finds a record without its plan order


def _resumable_stages(folder: Path, campaign, rig, simulate: bool, new_run: bool) -> list:
    """The stages of the folder's journal when :func:`acquisition.run.folder.open_folder` will
    resume it (same campaign, rig and mode, no ``new_run``); else none."""
    from acquisition.run.folder import resumable_meta

    meta = resumable_meta(folder, campaign, rig, simulate, new_run)
    return read_fly_stages(meta) if meta is not None else []


def _roundtrip(stage):
    from acquisition.designs.adaptive_fly import FlyStage

    return FlyStage.from_record(json.loads(json.dumps(stage.to_record())))


@holding_folder  # one runner per folder (acquisition.run.folder_lock)
def run_adaptive_fly(campaign, rig, folder, *, calibrations=(), white=None, simulate: bool = False,
                     new_run: bool = False, progress=None, clock=None, retries: int = 2, prompt=None):
    """Run or resume an adaptive fly campaign (module notes); returns a
    :class:`acquisition.run.folder.RunResult` (``samples_done``: configurations the flown items
    passed through, ``samples_planned``: those of all stages decided). Raises
    :class:`~acquisition.run.runner.RunInterrupted` / :class:`~acquisition.run.runner.RunFault` with
    a resumable journal; ValueError (one line) before anything is written for a campaign
    that cannot fly on this rig or a budget below the pilot."""
    from acquisition.designs.adaptive_fly import build_fly_plan, check_adaptive_fly, next_fly_stage, pilot_fly_stage
    from acquisition.designs.adaptive_fly_model import assess_fly
    from acquisition.reduction.reduce import load_samples
    from acquisition.run.bench import open_bench
    from acquisition.run.fly_runner import FlyRunner
    from acquisition.run.folder import calibrations_in_force, open_folder, run_result, runs_so_far, software_version
    from acquisition.scans.fly import check_fly_detector

    check_adaptive_fly(campaign)
    check_fly_detector(campaign, rig)
    folder = Path(folder)
    stages = _resumable_stages(folder, campaign, rig, simulate, new_run)
    fresh = not stages
    if fresh:
        stages = [_roundtrip(pilot_fly_stage(campaign, rig))]
    fly = build_fly_plan(campaign, rig, stages)
    journal, plan = open_folder(folder, campaign, rig, fly.plan, new_run=new_run, simulate=simulate)
    fly = replace(fly, plan=plan)
    if fresh:
        _record(journal, fly, stages[0], stages)
    ids = calibrations_in_force(Path(folder), calibrations, white)
    since = runs_so_far(journal)
    taken = 0
    with journal, open_bench(rig, simulate=simulate, clock=clock) as bench:
        while True:
            st = stages[-1]
            log.info("adaptive fly stage %d (%s): %d sweeps, %d readings, %.0f s planned", st.number, st.kind,
                     len(st.sweeps), st.readings, st.planned_s)
            runner = FlyRunner(fly, bench, journal, retries=retries, progress=progress,
                               software_version=software_version(), calibration_ids=ids, prompt=prompt, white=white)
            taken += runner.run()
            samples = load_samples(folder, white=white)
            got = next_fly_stage(campaign, rig, samples, stages)
            if got is None:
                final = assess_fly(campaign, samples)
                journal.set_meta(FINAL_KEY, json.dumps({k: final[k] for k in ("samples", "fit", "error_estimate")}
                                                       | {"stages": len(stages)}))
                break
            stages.append(_roundtrip(got[0]))
            fly = build_fly_plan(campaign, rig, stages)
            _record(journal, fly, stages[-1], stages)
        return run_result(folder, journal, taken, runner.configurations_done(), len(fly.plan), since)
