"""acquisition.methods: every design kind with every scan mode; a parsed campaign's method; the
reconstruction ``gonio process`` takes by default; what runs first (the design's plan, its fly
plan, or a staged design's pilot); the two scan modes' plans, records and held-out groups."""

from __future__ import annotations

import json
import tomllib
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from acquisition.campaign import parse_campaign
from acquisition.designs import DESIGNS
from acquisition.designs.adaptive_fly_model import ADAPTIVE_FLY_STAGES, path_ids
from acquisition.designs.adaptive_stages import ADAPTIVE_STAGES
from acquisition.methods import METHODS, SCAN_MODES, STAGE_POLICIES, Fly, StopAndGo, method_for
from acquisition.planner import make_plan
from acquisition.run.journal import FLY_PLAN_META
from acquisition.scans.fly import FlyPlan
from drivers.rig import load_rig, parse_rig

from ..folders import DEFAULTS, demo_campaign_text
from .test_camera_campaign import camera_rig_text

UNIFORM = demo_campaign_text(4)
FLY = UNIFORM + '\n[scan]\nmode = "fly"\n'
HALF_DIFF = UNIFORM.replace("[grid]\nresolution = 4\n", '[design]\nkind = "half-diff"\ntheta_h_steps = 4\n'
                            "theta_d_steps = 4\nphi_d_steps = 4\n\n[grid]\n")
ADAPTIVE = (DEFAULTS / "demo_adaptive.toml").read_text()
assert "resolution = 4" in UNIFORM and 'kind = "half-diff"' in HALF_DIFF and 'kind = "adaptive"' in ADAPTIVE


def parse(text: str, name: str = "c.toml"):
    return parse_campaign(tomllib.loads(text), name, text)


@pytest.fixture(scope="module")
def rig():
    return load_rig(DEFAULTS / "demo_rig.toml")


def test_every_design_composes_with_every_scan_mode():
    assert set(METHODS) == {(d, m) for d in DESIGNS for m in SCAN_MODES}
    for (design, mode), method in METHODS.items():
        assert method.design == design and method.scan is SCAN_MODES[mode] and method.scan.mode == mode
        assert method.policy is STAGE_POLICIES.get((design, mode)) and method.staged == (method.policy is not None)
    assert METHODS["adaptive", "stop-and-go"].policy is ADAPTIVE_STAGES
    assert METHODS["adaptive", "fly"].policy is ADAPTIVE_FLY_STAGES
    assert not METHODS["uniform", "stop-and-go"].staged and not METHODS["half-diff", "fly"].staged


@pytest.mark.parametrize("text, key", [(UNIFORM, ("uniform", "stop-and-go")), (FLY, ("uniform", "fly")),
                                       (HALF_DIFF, ("half-diff", "stop-and-go")), (ADAPTIVE, ("adaptive", "stop-and-go")),
                                       (ADAPTIVE + '\n[scan]\nmode = "fly"\n', ("adaptive", "fly"))])
def test_a_parsed_campaign_resolves_to_its_method(text, key):
    assert method_for(parse(text)) is METHODS[key]


def test_only_a_design_with_its_own_matrix_measured_stop_and_go_is_binned():
    assert METHODS["uniform", "stop-and-go"].reconstruction == "binned"
    assert METHODS["half-diff", "stop-and-go"].reconstruction == "binned"
    assert METHODS["adaptive", "stop-and-go"].reconstruction == "scattered"  # placements on no grid
    for (design, mode), method in METHODS.items():
        own = DESIGNS[design].OWN_MATRIX is not None
        assert method.reconstruction == ("binned" if own and mode == "stop-and-go" else "scattered"), (design, mode)
    assert {m.reconstruction for (_, mode), m in METHODS.items() if mode == "fly"} == {"scattered"}  # readings smeared


def test_a_design_without_stages_runs_its_plan_first(rig):
    campaign = parse(UNIFORM)
    first, plan = method_for(campaign).first_plan(campaign, rig), make_plan(campaign, rig)
    np.testing.assert_array_equal(first.grid_index, plan.grid_index)
    np.testing.assert_array_equal(first.theta_o, plan.theta_o)
    assert first.summary() == plan.summary() and len(first) > 0
    assert method_for(campaign).reconstruct(campaign, None) is None  # the generic reconstruction


def test_a_fly_campaign_runs_a_fly_plan_on_its_design_plan(rig):
    campaign = parse(FLY)
    first = method_for(campaign).first_plan(campaign, rig)
    assert isinstance(first, FlyPlan)
    np.testing.assert_array_equal(first.plan.grid_index, make_plan(campaign, rig).grid_index)
    assert sorted(c for it in first.items for c in it.configurations) == list(range(len(first.plan)))


def test_a_staged_design_runs_its_pilot_first(rig):
    campaign = parse(ADAPTIVE)
    first = method_for(campaign).first_plan(campaign, rig)
    pilot = ADAPTIVE_STAGES.pilot(campaign, rig)
    np.testing.assert_array_equal(first.grid_index, ADAPTIVE_STAGES.build(campaign, rig, [pilot]).grid_index)
    assert len(first) == len(pilot) == len(make_plan(campaign, rig))  # an adaptive campaign plans its pilot


def test_nothing_to_measure_and_a_camera_fly_scan_are_refused_before_anything_runs(rig, tmp_path):
    empty = parse(UNIFORM.replace("max_zenith_deg = 80.0", "max_zenith_deg = 1.0"), "empty.toml")
    with pytest.raises(ValueError, match=r"^empty\.toml: .* leaves no configuration to measure on rig"):
        method_for(empty).first_plan(empty, rig)
    camera = parse_rig(tomllib.loads(camera_rig_text()), "camera.toml")
    for text in (FLY, ADAPTIVE + '\n[scan]\nmode = "fly"\n'):
        campaign = parse(text, "fly.toml")
        with pytest.raises(ValueError, match=r'^fly\.toml: scan\.mode: "fly" .* is a camera, which measures stop-and-go only'):
            method_for(campaign).first_plan(campaign, camera)


def test_stop_and_go_runs_the_plan_itself(rig):
    campaign = parse(UNIFORM)
    plan = make_plan(campaign, rig)
    other = make_plan(replace(campaign, grid=replace(campaign.grid, resolution=3)), rig)
    scan = StopAndGo()
    assert scan.prepare(campaign, rig, plan) is plan and scan.plan(plan) is plan and scan.with_plan(plan, other) is other
    assert scan.check(campaign, rig) is None and scan.summary(plan) == plan.summary()
    assert scan.meta(plan) == [] and scan.stage_summary() == {} and scan.groups(None) is None


def test_a_fly_scan_records_its_plan_and_holds_out_whole_paths(rig):
    campaign = parse(FLY)
    scan = Fly()
    fly = scan.prepare(campaign, rig, make_plan(campaign, rig))
    recorded = scan.plan(fly)
    assert recorded.estimate == fly.estimate and np.array_equal(recorded.grid_index, fly.plan.grid_index)
    other = make_plan(parse(FLY.replace("resolution = 4", "resolution = 3")), rig)
    assert scan.with_plan(fly, other).plan is other and scan.with_plan(fly, other).items == fly.items
    ((key, value),) = scan.meta(fly)
    assert key == FLY_PLAN_META and json.loads(value) == json.loads(json.dumps(fly.to_json()))
    assert scan.stage_summary() == {"scan": "fly"} and scan.summary(fly) == fly.summary()
    # held out together: the samples of one sweep plane (both sides of the pole), each plane apart
    samples = SimpleNamespace(phi_i=np.zeros(4), theta_i=np.array([30.0, 30.0, 30.0, 40.0]),
                              phi_o=np.array([190.0, 10.0, 200.0, 190.0]), theta_o=np.array([50.0, 20.0, 50.0, 50.0]))
    groups = scan.groups(samples)
    np.testing.assert_array_equal(groups, path_ids(samples))
    assert groups[0] == groups[1] and len(set(groups.tolist())) == 3


@pytest.mark.parametrize("text,expected", [(UNIFORM, 4), (FLY, 4), (HALF_DIFF, 4), (ADAPTIVE, 16)])
def test_the_default_matrix_resolution_is_the_designs(text, expected):
    c = parse(text)
    assert method_for(c).matrix_resolution(c) == c.design.matrix_resolution(c) == expected
