"""acquisition.designs.adaptive_fly_model: path ids are the sweep planes, the candidate sweeps in
their fixed order, the next stage refused when the budget is spent or the data are too few, and
the flown stage policy's pilot, records and plan. (Its decisions on a run's data, and the runs
themselves: test_adaptive_fly.py.)"""

import logging
from dataclasses import replace

import numpy as np
import pytest

from acquisition.designs import adaptive_fly_model
from acquisition.designs.adaptive_fly import CANDIDATE_THETA_STEP_DEG, FlyStage, build_fly_plan, pilot_fly_stage
from acquisition.designs.adaptive_fly_model import ADAPTIVE_FLY_STAGES, candidate_sweeps, next_fly_stage
from drivers.rig import load_rig

from .test_adaptive_fly import BUDGET_H, DEMO_RIG, campaign


@pytest.fixture(scope="module")
def rig():
    return load_rig(DEMO_RIG)


def test_path_ids_are_the_sweep_planes():
    from types import SimpleNamespace

    # one plane (ψ = 10°) on both sides of the pole, another plane, another light zenith
    phi_i = np.array([0.0, 0.0, 0.0, 0.0, 0.0])
    theta_i = np.array([30.0, 30.0, 30.0, 30.0, 40.0])
    phi_o = np.array([190.0, 10.0, 190.0, 200.0, 190.0])
    theta_o = np.array([50.0, 20.0, 70.0, 50.0, 50.0])
    ids = adaptive_fly_model.path_ids(SimpleNamespace(phi_i=phi_i, theta_i=theta_i, phi_o=phi_o, theta_o=theta_o))
    assert ids[0] == ids[1] == ids[2] and len({ids[0], ids[3], ids[4]}) == 3


def test_the_candidate_sweeps_cover_the_zenith_range_and_both_sides_of_the_plane(rig):
    c = campaign()
    sweeps = candidate_sweeps(c, rig)
    assert sweeps == candidate_sweeps(c, rig) and len({s.key() for s in sweeps}) == len(sweeps)  # fixed, no repeats
    assert {s.phi_i for s in sweeps} == {0.0}  # isotropic: one light azimuth
    thetas = sorted({s.theta_i for s in sweeps})
    assert thetas[0] == 0.0 and np.allclose(np.diff(thetas), CANDIDATE_THETA_STEP_DEG) and thetas[-1] <= 80.0
    psis = sorted({s.psi for s in sweeps})
    assert 0.0 in psis and all(-90.0 < p <= 90.0 for p in psis)
    assert {p for p in psis if 0 < p < 90} == {-p for p in psis if -90 < p < 0}  # mirrored about the plane
    aniso = candidate_sweeps(replace(c, isotropic=False), rig)  # an anisotropic sample: every 30° of φi
    assert sorted({s.phi_i for s in aniso}) == list(np.arange(0.0, 360.0, 30.0))


def test_no_stage_follows_once_the_budget_is_spent(rig, caplog):
    c = campaign()
    spent = replace(pilot_fly_stage(c, rig), planned_s=BUDGET_H * 3600.0)
    with caplog.at_level(logging.INFO, logger="acquisition.designs.adaptive_fly"):
        assert next_fly_stage(c, rig, None, [spent]) is None  # decided before any data is looked at
    assert "budget left, less than" in caplog.text


def test_too_few_samples_place_no_stage(rig, caplog):
    from processing.photocell import PhotocellBRDF

    class Samples:  # ten valid readings: fewer than two neighbourhoods of the error estimate
        phi_i = theta_i = phi_o = theta_o = np.zeros(10)
        brdf = PhotocellBRDF(np.zeros(10), np.zeros(10), np.ones(10, dtype=bool))

    c = campaign()
    with caplog.at_level(logging.WARNING, logger="acquisition.designs.adaptive_fly"):
        assert next_fly_stage(c, rig, Samples, [pilot_fly_stage(c, rig)]) is None
    assert "10 valid samples, too few to place a stage" in caplog.text


def test_the_flown_policy_is_the_pilot_sweeps_their_records_and_the_fly_plan(rig, monkeypatch):
    c = campaign()
    pilot = ADAPTIVE_FLY_STAGES.pilot(c, rig)
    assert pilot == pilot_fly_stage(c, rig) and pilot.kind == "pilot" and pilot.number == 0
    assert ADAPTIVE_FLY_STAGES.from_record(pilot.to_record()) == pilot == FlyStage.from_record(pilot.to_record())
    fly = ADAPTIVE_FLY_STAGES.build(c, rig, [pilot])
    assert fly.to_json() == build_fly_plan(c, rig, [pilot]).to_json()
    assert ADAPTIVE_FLY_STAGES.describe(pilot, fly) == (f"adaptive fly stage 0 (pilot): {len(pilot.sweeps)} sweeps, "
                                                        f"{pilot.readings} readings, {pilot.planned_s:.0f} s planned")
    assert ADAPTIVE_FLY_STAGES.stage_key.format(3) == "adaptive_fly_stage_003"
    assert ADAPTIVE_FLY_STAGES.final_key == "adaptive_fly_final"
    # the next stage is the module's next_fly_stage, looked up when asked (the resume tests replace it)
    monkeypatch.setattr(adaptive_fly_model, "next_fly_stage", lambda *args: ("stage", "its fly plan"))
    assert ADAPTIVE_FLY_STAGES.decide(c, rig, None, [pilot]) == ("stage", None)
    built = {"samples": 1, "fit": None, "error_estimate": {"loo": 0.1, "regions": 0.1}, "brdf": "its reconstruction"}

    def reached(campaign, rig, samples, stages, final):  # the target reached: the decision built the assessment
        final.update(built)

    monkeypatch.setattr(adaptive_fly_model, "next_fly_stage", reached)
    monkeypatch.setattr(adaptive_fly_model, "assess_fly", lambda *args: pytest.fail("the assessment built again"))
    assert ADAPTIVE_FLY_STAGES.decide(c, rig, None, [pilot]) == (None, built)
