"""acquisition.study.simulated_runs: a campaign (or a given stop-and-go plan) run simulated by the
runner into a folder and reduced; a staged design's study through the runner — its stages as the
journal records them, the planned hours, the final assessment — in a temporary folder that is
gone afterwards unless one is given; a design without stages has none to study."""

from __future__ import annotations

import tempfile
import tomllib
from dataclasses import replace

import numpy as np
import pytest

from acquisition.campaign import parse_campaign
from acquisition.designs.adaptive_stages import ADAPTIVE_STAGES, AdaptiveStudy
from acquisition.planner import make_plan
from acquisition.reduction.reduce import load_samples
from acquisition.run.journal import Journal
from acquisition.run.staged import read_stages
from acquisition.study.simulated_runs import SimulatedRun, simulated_run, staged_study
from drivers.rig import load_rig

from ..folders import DEFAULTS, demo_campaign_text
from .test_adaptive_stages import campaign as adaptive_campaign

BUDGET_H = 0.04


@pytest.fixture(scope="module")
def rig():
    return load_rig(DEFAULTS / "demo_rig.toml")


@pytest.fixture(scope="module")
def uniform():
    text = demo_campaign_text(3)
    return parse_campaign(tomllib.loads(text), "uniform.toml", text)


def first(plan, k: int):
    """The plan's first ``k`` configurations in reverse order: a plan of the same campaign."""
    pick = np.arange(k)[::-1]
    return replace(plan, phi_i=plan.phi_i[pick], theta_i=plan.theta_i[pick], phi_o=plan.phi_o[pick],
                   theta_o=plan.theta_o[pick], joints={n: v[pick] for n, v in plan.joints.items()},
                   grid_index=plan.grid_index[pick])


def test_a_simulated_run_is_the_folders_samples_and_its_hardware_time(uniform, rig, tmp_path):
    samples, hardware_s = simulated_run(uniform, rig, tmp_path / "run")
    plan = make_plan(uniform, rig)
    again = load_samples(tmp_path / "run")
    np.testing.assert_array_equal(samples.brdf.f_r, again.brdf.f_r)
    assert len(samples.phi_i) == len(plan) and samples.brdf.valid.all() and hardware_s > 0
    with Journal.open(tmp_path / "run", read_only=True) as j:
        assert sorted(r.config_index for r in j.rows("sample")) == sorted(plan.grid_index.tolist())


def test_a_given_plan_is_what_runs(uniform, rig, tmp_path):
    plan = first(make_plan(uniform, rig), 7)
    samples, hardware_s = simulated_run(uniform, rig, tmp_path / "run", plan=plan)
    with Journal.open(tmp_path / "run", read_only=True) as j:
        assert [r.config_index for r in j.rows("sample")] == plan.grid_index.tolist()  # in the plan's order
    assert len(samples.phi_i) == 7 and hardware_s < simulated_run(uniform, rig, tmp_path / "whole")[1]


def test_a_staged_study_is_what_the_journal_records(rig, tmp_path):
    c = adaptive_campaign(budget=BUDGET_H)
    study = staged_study(c, rig, tmp_path / "staged")
    assert isinstance(study, AdaptiveStudy) and isinstance(study.run, SimulatedRun)
    with Journal.open(tmp_path / "staged", read_only=True) as j:
        recorded = read_stages(j.meta(), ADAPTIVE_STAGES)
        rows = list(j.rows("sample"))
    assert list(study.stages) == recorded and [s.kind for s in recorded][:2] == ["pilot", "warped"]
    assert study.hours == pytest.approx(sum(s.planned_s for s in recorded) / 3600.0, rel=1e-15)
    assert 0 < study.hours <= BUDGET_H
    assert study.configurations == len(rows) == len(study.run.phi_i)
    s = load_samples(tmp_path / "staged")
    np.testing.assert_array_equal(study.run.brdf.f_r, s.brdf.f_r)
    assert (study.run.isotropic, study.run.reciprocal) == (c.isotropic, c.reciprocal) and study.run.hardware_s > 0
    assert study.fit is not None and study.estimate["regions"] > 0 and study.estimate["loo"] > 0
    f = study.brdf.eval(np.array([[0.0, 0.0, 1.0]]), np.array([[0.0, 0.0, 1.0]]))
    assert np.all(np.isfinite(f)) and np.all(f > 0)


def test_a_staged_study_without_a_folder_leaves_nothing_behind(rig, tmp_path, monkeypatch):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # where its temporary folder goes
    study = staged_study(adaptive_campaign(budget=BUDGET_H), rig)
    assert study.configurations > 0 and list(tmp_path.iterdir()) == []


def test_a_design_without_stages_has_none_to_study(uniform, rig, tmp_path):
    with pytest.raises(ValueError, match=r"^uniform\.toml: design\.kind: 'uniform' has no stages to study$"):
        staged_study(uniform, rig, tmp_path / "never")
    assert not (tmp_path / "never").exists()
