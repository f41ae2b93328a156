"""An adaptive campaign on the bench: stage after stage through the ordinary runner, every
stage journalled before it runs, so that a resumed campaign makes the same decisions.

:func:`run_adaptive` (called by :func:`acquisition.run.folder.run_campaign` for ``[design] kind =
"adaptive"``) keeps one growing plan — the stages concatenated (:func:`acquisition.designs.adaptive_stages.build_plan`,
config indices unique across stages) — and runs it with :class:`acquisition.run.runner.Runner`
once per stage: each runner measures what the journal does not hold yet, with darks and
whites as the runner schedules them (a white at the start, by the cadence, and at the end of
every stage, which is the start of the next one: the runner takes no second white there).
Between stages the runner parks the arms, and the samples so far are reduced
(:func:`acquisition.reduction.reduce.load_samples`) and handed to :func:`acquisition.designs.adaptive_stages.next_stage`.

Journal records (``meta`` table, JSON): ``adaptive_stage_NNN`` for stage NNN —
:meth:`acquisition.designs.adaptive_stages.Stage.to_record`: stage number, kind, configurations in plan
order with their config indices, candidates and left-out counts, planned seconds and the
whole estimate, the fit that placed it, the error estimate that led to it, a note — written
*before* the stage's first row; ``plan_order`` and ``plan_summary`` updated with it (the
summary's ``adaptive`` entry: stages and planned hours so far). When no stage follows,
``adaptive_final`` holds the fit and the error estimate of all the samples
(:func:`acquisition.designs.adaptive_stages.assess`). On resume the recorded
stages are taken as they are (the plan is rebuilt from their angles), the unfinished one is
completed, and later ones are decided from the data, as an uninterrupted run decides them:
the decision sees the same journal rows either way.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

from acquisition.run.folder_lock import holding_folder

log = logging.getLogger(__name__)

#: The meta key of stage n's record.
STAGE_KEY = "adaptive_stage_{:03d}"
#: The meta key of the assessment after the last stage (fit and error estimate of all samples).
FINAL_KEY = "adaptive_final"


def read_stages(meta: dict) -> list:
    """The stages recorded in a journal's meta, in order (a gap is a corrupt journal)."""
    from acquisition.designs.adaptive_stages import Stage

    stages: list[Stage] = []
    while STAGE_KEY.format(len(stages)) in meta:
        stages.append(Stage.from_record(json.loads(meta[STAGE_KEY.format(len(stages))])))
    extra = [k for k in meta if k.startswith("adaptive_stage_") and k not in {STAGE_KEY.format(i) for i in range(len(stages))}]
    if extra:
        raise ValueError(f"journal: adaptive stage records out of sequence ({sorted(extra)[0]} after {len(stages)} "
                         "stages); the journal is corrupt")
    return stages


def _record(journal, plan, stage, stages) -> None:
    """Stage's record, then the plan's order and summary in one transaction."""
    summary = plan.summary()
    summary["adaptive"] = {"stages": len(stages), "planned_h": sum(s.planned_s for s in stages) / 3600.0,
                           "kinds": [s.kind for s in stages]}
    entries = [(STAGE_KEY.format(stage.number), json.dumps(stage.to_record())),
               ("plan_order", json.dumps([int(g) for g in plan.grid_index])), ("plan_summary", json.dumps(summary))]
    journal.set_meta_many(entries)  # one transaction: a resume never finds a record without its plan order


def _resumable_stages(folder: Path, campaign, rig, simulate: bool, new_run: bool) -> list:
    """The stages recorded in the folder's journal when :func:`acquisition.run.folder.open_folder`
    will resume it (same campaign, rig and mode, no ``new_run``); else none."""
    from acquisition.run.folder import resumable_meta

    meta = resumable_meta(folder, campaign, rig, simulate, new_run)
    return read_stages(meta) if meta is not None else []


@holding_folder  # one runner per folder (acquisition.run.folder_lock)
def run_adaptive(campaign, rig, folder, *, calibrations=(), white=None, simulate: bool = False, new_run: bool = False,
                 progress=None, clock=None, retries: int = 2, prompt=None):
    """Run or resume an adaptive campaign (module notes); returns a
    :class:`acquisition.run.folder.RunResult` (``samples_planned``: all stages decided)."""
    from acquisition.designs.adaptive_stages import Stage, assess, build_plan, check_adaptive, next_stage, pilot_stage
    from acquisition.reduction.reduce import load_samples
    from acquisition.run.bench import open_bench
    from acquisition.run.folder import calibrations_in_force, open_folder, run_result, runs_so_far, software_version
    from acquisition.run.runner import Runner

    check_adaptive(campaign)
    folder = Path(folder)
    stages = _resumable_stages(folder, campaign, rig, simulate, new_run)
    fresh = not stages
    if fresh:  # the pilot needs no data; its record round-trips through JSON as every stage's does
        stages = [Stage.from_record(json.loads(json.dumps(pilot_stage(campaign, rig).to_record())))]
    plan = build_plan(campaign, rig, stages)
    journal, plan = open_folder(folder, campaign, rig, plan, new_run=new_run, simulate=simulate)
    if fresh:
        _record(journal, plan, stages[0], stages)
    ids = calibrations_in_force(Path(folder), calibrations, white)
    since = runs_so_far(journal)
    taken = 0
    with journal, open_bench(rig, simulate=simulate, clock=clock) as bench:
        while True:
            log.info("adaptive stage %d (%s): %d configurations, %.0f s planned; %d in the plan", stages[-1].number,
                     stages[-1].kind, len(stages[-1]), stages[-1].planned_s, len(plan))
            runner = Runner(plan, bench, journal, retries=retries, progress=progress,
                            software_version=software_version(), calibration_ids=ids, prompt=prompt, white=white)
            taken += runner.run()
            samples = load_samples(folder, white=white)
            stage = next_stage(campaign, rig, samples, stages)
            if stage is None:
                final = assess(campaign, samples)
                journal.set_meta(FINAL_KEY, json.dumps({k: final[k] for k in ("samples", "fit", "error_estimate")}
                                                       | {"stages": len(stages)}))
                break
            stage = Stage.from_record(json.loads(json.dumps(stage.to_record())))
            stages.append(stage)
            plan = build_plan(campaign, rig, stages)
            _record(journal, plan, stage, stages)
        return run_result(folder, journal, taken, journal.count("sample"), len(plan), since)
