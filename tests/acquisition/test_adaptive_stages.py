"""acquisition.designs.adaptive_stages: the pilot stage through the planner, the stage decisions
(pure, within the budget), journalled stages and resume after SIGKILL or between stages. (The
design's keys and pilot configurations: test_designs_adaptive.py; its model: test_adaptive_model.py.)"""

import csv
import json
import signal
import sqlite3
import subprocess
import sys
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from acquisition.campaign import parse_campaign
from acquisition.designs import adaptive_stages as adaptive
from acquisition.designs.adaptive_stages import (
    ADAPTIVE_STAGES,
    Stage,
    adaptive_study,
    build_plan,
    next_stage,
    pilot_stage,
)
from acquisition.planner import make_plan
from acquisition.products.export import export_csv
from acquisition.run import staged
from acquisition.run.journal import Journal
from acquisition.run.staged import run_campaign
from drivers.rig import load_rig

from ..waiting import wait_until

STAGE_KEY, FINAL_KEY = ADAPTIVE_STAGES.stage_key, ADAPTIVE_STAGES.final_key


def read_stages(meta):
    return staged.read_stages(meta, ADAPTIVE_STAGES)

DEMO_RIG = Path(__file__).parents[2] / "acquisition" / "defaults" / "demo_rig.toml"

CAMPAIGN = """
[campaign]
name = "adaptive-test"
seed = 3

[design]
kind = "adaptive"
budget_h = {budget}
pilot_steps = 8
{extra}

[grid]
max_zenith_deg = 80.0

[symmetry]
isotropic = true
reciprocal = true

[capture]
exposures_s = [0.02]
repeats = 2

[reference]
dark_every = 40
white_every_s = 120
white_reflectance = 0.99
white_config_deg = [0.0, 10.0, 180.0, 30.0]
"""


def campaign(budget=0.04, extra="", path="adaptive.toml"):
    text = CAMPAIGN.format(budget=budget, extra=extra)
    return parse_campaign(tomllib.loads(text), path, text)


@pytest.fixture(scope="module")
def rig():
    return load_rig(DEMO_RIG)


# -- the pilot -------------------------------------------------------------------------------------
def test_pilot_is_the_retro_line_and_the_specular_plane_through_the_planner(rig):
    c = campaign()
    plan = make_plan(c, rig)  # an adaptive campaign's plan is its pilot's
    steps, zmax, sep = 8, 80.0, rig.geometry.min_separation_deg + adaptive.RETRO_MARGIN_DEG
    assert plan.full_grid == steps + steps * steps
    t = np.linspace(0, zmax, steps)
    # the specular plane's θi = θo = 0 is the light's own direction: left out by the rig's reason
    assert plan.left_out["occlusion"] == 1
    # reciprocity pairs (θi, θo) with (θo, θi) in the plane: one of each measured
    assert plan.left_out["symmetry"] == steps * (steps - 1) // 2
    assert len(plan) == steps + steps * (steps + 1) // 2 - 1
    retro = np.isclose(np.mod(plan.phi_o - plan.phi_i, 360.0), 0.0)
    assert retro.sum() == steps
    np.testing.assert_allclose(np.abs(plan.theta_o[retro] - plan.theta_i[retro]), sep)
    assert np.all(plan.theta_o[retro] <= zmax) and set(np.round(plan.theta_i[retro], 9)) <= set(np.round(t, 9))
    spec = np.isclose(np.mod(plan.phi_o - plan.phi_i, 360.0), 180.0)
    assert spec.sum() == len(plan) - steps and np.all(plan.phi_i == 0.0)
    stage = pilot_stage(c, rig)
    assert stage.kind == "pilot" and stage.planned_s == plan.estimate["total_s"] and len(stage) == len(plan)


# -- decisions -------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def study(rig):
    return adaptive_study(campaign(budget=0.06), rig)


def test_study_stages_spend_the_budget_with_unique_indices(study):
    kinds = [s.kind for s in study.stages]
    assert kinds[:2] == ["pilot", "warped"] and set(kinds[2:]) <= {"refine"} and len(kinds) >= 3
    budget_s = 0.06 * 3600
    planned = sum(s.planned_s for s in study.stages)
    assert planned <= budget_s and study.hours == planned / 3600
    # what is left is less than the smallest stage the design would start
    assert budget_s - planned < adaptive.MIN_STAGE_FRACTION * 0.15 * budget_s
    index = [g for s in study.stages for g in s.grid_index]
    assert len(set(index)) == len(index) == len(study.run)
    for s in study.stages[1:]:
        assert s.fit is not None and s.error["regions"] > 0 and s.error["loo"] > 0
    assert study.stages[0].error is None
    # half/difference placements: the structurally empty ones are left out by their reasons, as the planner does
    warped = study.stages[1]
    assert warped.left_out["below-horizon"] + warped.left_out["beyond-zenith-limit"] > 0
    assert warped.candidates == len(warped) + sum(warped.left_out.values())


def test_next_stage_is_a_pure_function_of_the_data(rig, study):
    from acquisition.study.fast_study import simulate_plan

    c = campaign(budget=0.06)
    stages = list(study.stages[:2])
    run = simulate_plan(build_plan(c, rig, stages), rig=rig)
    a, b = next_stage(c, rig, run, stages), next_stage(c, rig, run, stages)
    assert a == b == study.stages[2]
    assert Stage.from_record(json.loads(json.dumps(a.to_record()))) == a


def test_a_budget_below_the_pilot_is_refused(rig):
    with pytest.raises(ValueError, match=r"adaptive.toml: design.budget_h: 0.005 h is less than the pilot alone"):
        adaptive_study(campaign(budget=0.005), rig)
    with pytest.raises(ValueError, match=r"design.budget_h"):
        run_campaign(campaign(budget=0.005), rig, Path("never-written"), simulate=True)
    assert not Path("never-written").exists()


def test_an_adaptive_fly_campaign_is_run_by_the_flown_stage_policy(rig):
    """One method per (design, scan): a fly scan's adaptive campaign gets the flown stages, not
    the stop-and-go ones (there is no runner of its own to send it to the wrong one)."""
    from acquisition.designs.adaptive_fly_model import ADAPTIVE_FLY_STAGES
    from acquisition.methods import method_for

    text = CAMPAIGN.format(budget=0.1, extra="") + '\n[scan]\nmode = "fly"\n'
    flown = method_for(parse_campaign(tomllib.loads(text), "fly.toml", text))
    assert flown.policy is ADAPTIVE_FLY_STAGES and flown.scan.mode == "fly" and flown.reconstruction == "scattered"
    text = CAMPAIGN.format(budget=0.1, extra="")
    assert method_for(parse_campaign(tomllib.loads(text), "a.toml", text)).policy is ADAPTIVE_STAGES


def test_target_error_stops_early(rig, study):
    reached = study.stages[2].error["regions"]
    c = campaign(budget=0.06, extra=f"target_error = {reached * 1.0001:.6g}")
    short = adaptive_study(c, rig)
    assert len(short.stages) == 2 and short.hours < study.hours


def test_a_target_reached_hands_its_assessment_to_the_record_not_built_again(rig, study, monkeypatch):
    """The decision that no stage follows built the reconstruction of all samples; the run loop
    records that one (ADAPTIVE_STAGES.decide), equal to what assess builds."""
    from acquisition.designs.adaptive_stages import ADAPTIVE_STAGES, assess
    from acquisition.study.fast_study import simulate_plan

    reached = study.stages[2].error["regions"]
    c = campaign(budget=0.06, extra=f"target_error = {reached * 1.0001:.6g}")
    short = adaptive_study(c, rig)
    run = simulate_plan(build_plan(c, rig, list(short.stages)), rig=rig)
    expected = assess(c, run)
    monkeypatch.setattr(adaptive, "assess", lambda *args: pytest.fail("the final assessment built again"))
    stage, final = ADAPTIVE_STAGES.decide(c, rig, run, list(short.stages))
    assert stage is None and final is not None
    assert {k: final[k] for k in ("samples", "fit", "error_estimate")} == \
        {k: expected[k] for k in ("samples", "fit", "error_estimate")}
    assert final["error_estimate"]["regions"] <= reached * 1.0001
    wi = np.array([[0.3, 0.1, 0.95], [0.0, 0.5, 0.87]])
    wo = np.array([[-0.3, -0.1, 0.95], [0.2, -0.4, 0.89]])
    np.testing.assert_array_equal(final["brdf"].eval(wi / np.linalg.norm(wi, axis=1, keepdims=True),
                                                      wo / np.linalg.norm(wo, axis=1, keepdims=True)),
                                  expected["brdf"].eval(wi / np.linalg.norm(wi, axis=1, keepdims=True),
                                                        wo / np.linalg.norm(wo, axis=1, keepdims=True)))


# -- the journalled run and resume ---------------------------------------------------------------------
def exported(folder, tmp_path, name):
    """The folder's export without its wall-clock column: the runs compared ran at other times."""
    out = tmp_path / f"{name}.csv"
    export_csv(folder, out)
    with out.open() as f:
        rows = list(csv.reader(f))
    wall = rows[0].index("time_utc")
    return [row[:wall] + row[wall + 1:] for row in rows]


def records(folder):
    with Journal.open(folder) as j:
        meta = j.meta()
    final = [meta[FINAL_KEY]] if FINAL_KEY in meta else []  # written once no stage follows
    return [meta[STAGE_KEY.format(i)] for i in range(len(read_stages(meta)))] + final


def committed_rows(folder) -> int:
    path = Journal.path_in(folder)
    if not path.exists():
        return 0
    try:
        conn = sqlite3.connect(f"{path.as_uri()}?mode=ro", uri=True)
        try:
            return int(conn.execute("SELECT count(*) FROM samples").fetchone()[0])
        finally:
            conn.close()
    except sqlite3.OperationalError:
        return 0


@pytest.fixture(scope="module")
def reference(tmp_path_factory, rig):
    tmp = tmp_path_factory.mktemp("adaptive-ref")
    path = tmp / "campaign.toml"
    path.write_text(CAMPAIGN.format(budget=0.07, extra=""))
    from acquisition.campaign import load_campaign

    c = load_campaign(path)
    result = run_campaign(c, rig, tmp / "ref", simulate=True)
    return path, c, tmp / "ref", result


def test_an_uninterrupted_run_journals_every_stage_before_it_runs(reference, tmp_path):
    path, c, ref, result = reference
    with Journal.open(ref) as j:
        meta = j.meta()
        rows = list(j.rows())
    stages = read_stages(meta)
    assert [s.kind for s in stages][:2] == ["pilot", "warped"] and len(stages) >= 3
    samples = [r for r in rows if r.kind == "sample"]
    assert result.samples_done == result.samples_planned == len(samples) == sum(len(s) for s in stages)
    # the stages' configurations, in stage order, are the rows' (config indices unique across stages)
    assert [r.config_index for r in samples] == [g for s in stages for g in s.grid_index]
    assert [(r.phi_i, r.theta_i, r.phi_o, r.theta_o) for r in samples] == \
        [cfg for s in stages for cfg in zip(s.phi_i, s.theta_i, s.phi_o, s.theta_o)]
    assert json.loads(meta["plan_order"]) == [g for s in stages for g in s.grid_index]
    assert json.loads(meta["plan_summary"])["adaptive"]["stages"] == len(stages)
    kinds = [r.kind for r in rows]
    assert kinds[:2] == ["dark", "white"] and kinds[-1] == "white"
    # a finished adaptive folder: nothing more to measure, the same decisions
    again = run_campaign(c, rig_of(path), ref, simulate=True)
    final = json.loads(meta[FINAL_KEY])
    assert final["stages"] == len(stages) and final["samples"] == len(samples) and final["error_estimate"]["regions"] > 0
    assert again.steps_taken == 0 and records(ref) == [json.dumps(s.to_record()) for s in stages] + [meta[FINAL_KEY]]


def rig_of(_path):
    return load_rig(DEMO_RIG)


def test_killed_between_stages_then_resumed_makes_the_same_decisions(reference, tmp_path, monkeypatch):
    path, c, ref, _ = reference
    calls = []
    real = adaptive.next_stage

    def stop_at_second(*args):
        calls.append(1)
        if len(calls) == 2:  # stage 1 measured, stage 2 not yet decided: the process dies here
            raise KeyboardInterrupt
        return real(*args)

    monkeypatch.setattr(adaptive, "next_stage", stop_at_second)
    out = tmp_path / "between"
    with pytest.raises(KeyboardInterrupt):
        run_campaign(c, load_rig(DEMO_RIG), out, simulate=True)
    assert len(records(out)) == 2
    monkeypatch.setattr(adaptive, "next_stage", real)
    run_campaign(c, load_rig(DEMO_RIG), out, simulate=True)
    assert records(out) == records(ref)
    assert exported(out, tmp_path, "between") == exported(ref, tmp_path, "ref")


def test_sigkill_during_a_refinement_stage_then_resume_equals_an_uninterrupted_run(reference, tmp_path):
    path, c, ref, result = reference
    with Journal.open(ref) as j:
        stages = read_stages(j.meta())
        rows = list(j.rows())
    first_refine = len(stages[0]) + len(stages[1])
    start = next(r.seq for r in rows if r.kind == "sample" and r.ordinal == first_refine)
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "acquisition.cli", "run", str(path), "--rig", str(DEMO_RIG), "--out", str(out),
           "--simulate", "--speed", f"{result.hardware_s / 3.0:.6g}"]
    kills = 0
    # kill once the journal holds a few rows of the first refinement stage, then at two more moments
    for target in (start + 2, start + 5, len(rows) - 2):
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            wait_until(lambda: proc.poll() is not None or committed_rows(out) >= target, f"row {target} or the end")
        finally:
            proc.kill()
            proc.wait()
        killed = proc.returncode == -signal.SIGKILL
        kills += killed
        if killed and target == start + 2:  # the first kill lands in the refinement stage, its record written
            assert len(records(out)) == 3 and start + 2 <= committed_rows(out) < len(rows)
    assert kills >= 2
    assert subprocess.run(cmd[:-2], capture_output=True).returncode == 0
    assert records(out) == records(ref)
    assert exported(out, tmp_path, "killed") == exported(ref, tmp_path, "ref")


def test_gonio_process_takes_an_adaptive_folder(reference, tmp_path):
    import shutil

    from acquisition.cli import main

    _, _, ref, result = reference
    folder = tmp_path / "copy"
    shutil.copytree(ref, folder)
    assert main(["process", str(folder), "--resolution", "4", "--terms", "2"]) == 0
    assert (folder / "products" / "report.md").is_file()


def test_rounding_noise_in_the_data_does_not_move_the_placements(rig, study):
    """What another BLAS's rounding would do to the fit and the LOO residuals: the decision
    sees them to DECISION_DIGITS, so the next stage is placed the same."""
    from acquisition.study.fast_study import simulate_plan
    from processing.photocell import PhotocellBRDF

    c = campaign(budget=0.06)
    stages = list(study.stages[:2])
    run = simulate_plan(build_plan(c, rig, stages), rig=rig)
    nudged = replace(run, brdf=PhotocellBRDF(run.brdf.f_r * (1 + 1e-12), run.brdf.sigma, run.brdf.valid))
    a, b = next_stage(c, rig, run, stages), next_stage(c, rig, nudged, stages)
    assert (a.phi_i, a.theta_i, a.phi_o, a.theta_o, a.grid_index, a.fit) == \
        (b.phi_i, b.theta_i, b.phi_o, b.theta_o, b.grid_index, b.fit)
