"""The adaptive design flown: pilot sweeps in the specular plane, the velocity profile from
the fitted lobe, refinement sweeps placed by the path-out error, the budget, journalled
stages and resume after SIGKILL, ``gonio run`` + ``gonio process`` on the folder."""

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

from acquisition.campaign import load_campaign, parse_campaign
from acquisition.designs import adaptive_fly_model
from acquisition.designs.adaptive_fly import (
    SMEAR_PER_SCALE,
    Sweep,
    build_fly_plan,
    fly_stage,
    pilot_fly_stage,
    speed_profile,
)
from acquisition.designs.adaptive_fly_model import ADAPTIVE_FLY_STAGES
from acquisition.products.export import export_csv
from acquisition.reduction.reduce import load_samples
from acquisition.run import staged
from acquisition.run.journal import Journal
from acquisition.run.staged import run_campaign
from acquisition.scans.fly import SWEEP_JOINT, path_reasons
from drivers.rig import load_rig

from ..waiting import wait_until

STAGE_KEY, FINAL_KEY = ADAPTIVE_FLY_STAGES.stage_key, ADAPTIVE_FLY_STAGES.final_key


def read_fly_stages(meta):
    return staged.read_stages(meta, ADAPTIVE_FLY_STAGES)

DEMO_RIG = Path(__file__).parents[2] / "acquisition" / "defaults" / "demo_rig.toml"

CAMPAIGN = """
[campaign]
name = "adaptive-fly-test"
seed = 3

[design]
kind = "adaptive"
budget_h = {budget}
pilot_steps = 6
{extra}

[grid]
max_zenith_deg = 80.0

[symmetry]
isotropic = true
reciprocal = true

[capture]
exposures_s = [0.02]
repeats = 1

[reference]
dark_every = 400
white_every_s = 120
white_reflectance = 0.99
white_config_deg = [0.0, 10.0, 180.0, 30.0]

[scan]
mode = "fly"
"""

BUDGET_H = 0.04


def campaign(budget=BUDGET_H, extra="", path="adaptive-fly.toml"):
    text = CAMPAIGN.format(budget=budget, extra=extra)
    return parse_campaign(tomllib.loads(text), path, text)


@pytest.fixture(scope="module")
def rig():
    return load_rig(DEMO_RIG)


def along(rig, seg, n=400):
    """Joints of a segment at n path fractions."""
    return seg.at_fraction(np.linspace(0.0, 1.0, n))


# -- the pilot and the profile ------------------------------------------------------------------------
def test_the_pilot_sweeps_the_specular_plane_through_the_pole(rig):
    c = campaign()
    stage = pilot_fly_stage(c, rig)
    assert stage.kind == "pilot" and [s.psi for s in stage.sweeps] == [0.0] * 6
    np.testing.assert_allclose([s.theta_i for s in stage.sweeps], np.linspace(0, 80, 6))
    fly = build_fly_plan(c, rig, [stage])
    p = fly.plan
    # in the plane: the detector opposite the light (specular side) or on its side (retro side)
    rel = np.mod(p.phi_o - p.phi_i, 360.0)
    assert np.all(np.isclose(rel, 180.0) | np.isclose(rel, 0.0) | np.isclose(rel, 360.0))
    assert np.any(np.isclose(rel, 0.0) | np.isclose(rel, 360.0))  # the retro side is swept too
    sep = rig.geometry.min_separation_deg
    for seg in fly.segments:
        assert seg.moving == (SWEEP_JOINT,)  # the light and the detector's azimuth held
        assert np.all(path_reasons(rig, along(rig, seg)) == 0)  # never closer to the light than allowed
    # every sweep but θi = 0 (where the light is at the pole) is cut around the light: two segments
    assert len(fly.segments) >= 2 * 5
    # the retro-reflection direction is approached to the minimum separation on each side
    for th in np.linspace(0, 80, 6)[1:]:
        ends = [seg.start_deg[SWEEP_JOINT] for seg in fly.segments if np.isclose(seg.start_deg["light_zenith"], th)] + \
               [seg.end_deg[SWEEP_JOINT] for seg in fly.segments if np.isclose(seg.start_deg["light_zenith"], th)]
        assert min(abs(abs(e) - th) for e in ends) <= sep + 1.0 + 1e-9
    assert stage.planned_s == pytest.approx(fly.estimate["total_s"]) and stage.planned_s < BUDGET_H * 3600


def test_a_budget_below_the_pilot_is_refused(rig):
    with pytest.raises(ValueError, match=r"design\.budget_h: 0\.001 h is less than the fly pilot"):
        pilot_fly_stage(campaign(budget=0.001), rig)


def test_the_velocity_profile_slows_down_where_the_lobe_is_steep(rig):
    from drivers.detector_timing import detector_timing

    c = campaign()
    vmax = rig.axes[SWEEP_JOINT].max_velocity_deg_s
    t_int = detector_timing(rig.detector).integration_s(c.exposures_s[0])
    sweep = [Sweep(0.0, 30.0, 0.0)]
    sharp = {"kd": 0.2, "ks": 0.6, "roughness": 0.03, "ior": 1.5}
    _, fly = fly_stage(c, rig, sweep, 1, "refine", 0, sharp, None)
    z = [(seg.start_deg[SWEEP_JOINT] + seg.end_deg[SWEEP_JOINT]) / 2 for seg in fly.segments]
    v = [seg.velocity_deg_s for seg in fly.segments]
    # the specular direction θo = 30° is at detector zenith −30° (the folded plane)
    near = [vi for zi, vi in zip(z, v) if abs(zi + 30.0) < 6.0]
    far = [vi for zi, vi in zip(z, v) if abs(zi + 30.0) > 20.0]
    assert near and far and max(near) < 0.75 * min(far) and max(far) == pytest.approx(vmax, rel=1e-9)
    # the smear per window at the peak stays within κ of the lobe's width there: a Beckmann
    # lobe of slope m is a Gaussian of σ ≈ √2 m rad in θo at normal-ish incidence
    sigma_deg = np.degrees(np.sqrt(2.0) * 0.03)
    assert min(near) * t_int <= SMEAR_PER_SCALE * sigma_deg * 1.5
    # the demo's broad lobe needs no slowing down: the axis maximum everywhere
    demo = {"kd": 0.25, "ks": 0.6, "roughness": 0.25, "ior": 1.5}
    _, fly = fly_stage(c, rig, sweep, 1, "refine", 0, demo, None)
    assert all(seg.velocity_deg_s == pytest.approx(vmax, rel=1e-9) for seg in fly.segments)
    assert speed_profile(c, rig, None) is None  # the pilot: the campaign's own speed


# -- the journalled run ----------------------------------------------------------------------------------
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
    final = [meta[FINAL_KEY]] if FINAL_KEY in meta else []
    return [meta[STAGE_KEY.format(i)] for i in range(len(read_fly_stages(meta)))] + final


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
    tmp = tmp_path_factory.mktemp("adaptive-fly-ref")
    path = tmp / "campaign.toml"
    path.write_text(CAMPAIGN.format(budget=BUDGET_H, extra=""))
    c = load_campaign(path)
    result = run_campaign(c, rig, tmp / "ref", simulate=True)
    return path, c, tmp / "ref", result


def test_an_uninterrupted_run_journals_every_stage_within_the_budget(reference, rig):
    path, c, ref, result = reference
    with Journal.open(ref) as j:
        meta = j.meta()
        rows = list(j.rows())
    stages = read_fly_stages(meta)
    assert [s.kind for s in stages][:3] == ["pilot", "spread", "refine"]
    assert sum(s.planned_s for s in stages) <= BUDGET_H * 3600.0
    segments = [r for r in rows if r.kind == "segment"]
    fly = build_fly_plan(c, rig, stages)
    assert json.loads(meta["fly_plan"]) == fly.to_json()  # the grown plan, as rebuilt from the records
    assert [r.device_state["fly"]["segment"] for r in segments] == [s.to_json() for s in fly.segments]
    assert [r.device_state["fly"]["count"] for r in segments] == [it.count for it in fly.items if it.kind == "segment"]
    assert result.samples_planned == len(fly.plan) and result.samples_done == len(fly.plan)
    # the refinement and spread stages fly at the profile's speed (the pilot at the campaign's)
    assert stages[1].fit is not None and stages[0].fit is None
    final = json.loads(meta[FINAL_KEY])
    assert final["stages"] == len(stages) and final["error_estimate"]["regions"] > 0
    again = run_campaign(c, rig, ref, simulate=True)
    assert again.steps_taken == 0 and records(ref)[-1] == meta[FINAL_KEY]


def test_a_refinement_stage_is_placed_by_the_data(reference, rig):
    from processing.photocell import PhotocellBRDF

    _, c, ref, _ = reference
    with Journal.open(ref) as j:
        stages = read_fly_stages(j.meta())
    samples = load_samples(ref)
    wide = campaign(budget=0.2)  # a stage of ~15 sweeps on the same data
    first, _ = adaptive_fly_model.next_fly_stage(wide, rig, samples, stages[:2])
    assert first.kind == "refine"  # (a pure function of the data: the resume tests)
    assert first.error["regions"] > 0 and len(first.sweeps) >= 10
    # a bump the reconstruction cannot predict from the neighbouring paths, on the pilot path at
    # θi = 32°, θo 52…68° off specular: the refinement sends more sweeps there
    bump = np.isclose(samples.theta_i, 32.0) & (np.abs(samples.theta_o - 60.0) < 8.0)
    assert bump.sum() > 10
    f = np.where(bump, samples.brdf.f_r * 3.0, samples.brdf.f_r)
    moved = replace(samples, brdf=PhotocellBRDF(f, samples.brdf.sigma, samples.brdf.valid))
    there, _ = adaptive_fly_model.next_fly_stage(wide, rig, moved, stages[:2])

    def near(stage):
        return sum(abs(s.theta_i - 32.0) <= 8.0 for s in stage.sweeps)

    assert there.error["regions"] > first.error["regions"]
    assert near(there) >= near(first) + 2, ([(s.theta_i, s.psi) for s in first.sweeps],
                                            [(s.theta_i, s.psi) for s in there.sweeps])


def test_sigkill_mid_stage_then_resume_makes_the_same_stages_and_rows(reference, tmp_path):
    path, c, ref, result = reference
    with Journal.open(ref) as j:
        stages = read_fly_stages(j.meta())
        rows = list(j.rows())
    n_pilot = sum(1 for d in stages[0].items)
    # the first row of the spread stage: after the pilot's items and their references
    start = [i for i, r in enumerate(rows) if r.kind in ("segment", "sample")][n_pilot]
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "acquisition.cli", "run", str(path), "--rig", str(DEMO_RIG), "--out", str(out),
           "--simulate", "--speed", f"{result.hardware_s / 4.0:.6g}"]
    kills = 0
    for target in (start + 2, start + 6, len(rows) - 2):
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            wait_until(lambda: proc.poll() is not None or committed_rows(out) >= target, f"row {target} or the end")
        finally:
            proc.kill()
            proc.wait()
        killed = proc.returncode == -signal.SIGKILL
        kills += killed
        if killed and target == start + 2:  # the kill lands in the spread stage, its record written
            assert len(records(out)) >= 2 and committed_rows(out) < len(rows)
    assert kills >= 2
    assert subprocess.run(cmd[:-2], capture_output=True).returncode == 0
    assert records(out) == records(ref)
    assert exported(out, tmp_path, "killed") == exported(ref, tmp_path, "ref")


def test_killed_between_stages_then_resumed_decides_the_same(reference, tmp_path, monkeypatch, rig):
    _, c, ref, _ = reference
    real = adaptive_fly_model.next_fly_stage
    calls = []

    def stop_at_second(*args):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args)

    monkeypatch.setattr(adaptive_fly_model, "next_fly_stage", stop_at_second)
    out = tmp_path / "between"
    with pytest.raises(KeyboardInterrupt):
        run_campaign(c, rig, out, simulate=True)
    assert len(records(out)) == 2
    monkeypatch.setattr(adaptive_fly_model, "next_fly_stage", real)
    run_campaign(c, rig, out, simulate=True)
    assert records(out) == records(ref)
    assert exported(out, tmp_path, "between") == exported(ref, tmp_path, "ref")


def test_gonio_run_and_process_an_adaptive_fly_folder(reference, tmp_path):
    from acquisition.cli import main

    path, _, _, _ = reference
    out = tmp_path / "cli"
    assert main(["run", str(path), "--rig", str(DEMO_RIG), "--out", str(out), "--simulate"]) == 0
    assert main(["process", str(out), "--resolution", "4", "--terms", "2"]) == 0
    assert (out / "products" / "report.md").is_file()


def test_gonio_plan_prints_the_flown_pilot(tmp_path, capsys):
    from acquisition.cli import main

    path = tmp_path / "af.toml"
    path.write_text(campaign().text)
    assert main(["plan", str(path), "--rig", str(DEMO_RIG)]) == 0
    out = capsys.readouterr().out
    assert "flown: sweeps in the specular plane" in out and "segments" in out and "time per reading" in out
    assert "stop-and-go above" not in out
