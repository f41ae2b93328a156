import itertools
from dataclasses import replace

import numpy as np
import pytest

from acquisition.campaign import Campaign, Grid
from acquisition.planner import make_plan, path_motion_s
from drivers.kinematics import classify, separation_deg
from drivers.rig import load_rig

from .test_manual import SIM_RIG

RIG = load_rig(SIM_RIG)


def explicit(isotropic, reciprocal, **lists):
    g = Grid(None, 90.0, **{k: tuple(float(x) for x in v) for k, v in lists.items()})
    return Campaign("t", grid=g, isotropic=isotropic, reciprocal=reciprocal)


LISTS = dict(theta_i_deg=[10, 30, 50, 84, 88], phi_i_deg=[0, 45, 90], theta_o_deg=[10, 30, 50, 88], phi_o_deg=[0, 45, 90, 180])


def brute_force(campaign, rig):
    """Symmetry classes and reasons by plain Python over every configuration."""
    g = campaign.grid
    configs = list(itertools.product(g.phi_i_deg, g.theta_i_deg, g.phi_o_deg, g.theta_o_deg))
    def key(c):
        p_i, t_i, p_o, t_o = c
        if campaign.isotropic:
            k1 = (round(t_i, 6), round(t_o, 6), round((p_o - p_i) % 360, 6))
            k2 = (round(t_o, 6), round(t_i, 6), round((p_i - p_o) % 360, 6))
        else:
            k1 = (round(p_i % 360, 6), round(t_i, 6), round(p_o % 360, 6), round(t_o, 6))
            k2 = (k1[2], k1[3], k1[0], k1[1])
        return min(k1, k2) if campaign.reciprocal else k1
    reasons = [int(classify(rig.kinematics, rig.geometry, rig.limits, *c)[0]) for c in configs]
    classes = {}
    for c, r in zip(configs, reasons):
        classes.setdefault(key(c), []).append(r)
    measured = sum(1 for rs in classes.values() if 0 in rs)
    return len(configs), measured


@pytest.mark.parametrize("iso,rec", [(False, False), (True, False), (False, True), (True, True)])
def test_counts_match_brute_force(iso, rec):
    rig = replace(RIG, geometry=replace(RIG.geometry, max_zenith_deg=85.0, min_separation_deg=5.0))
    c = explicit(iso, rec, **LISTS)
    plan = make_plan(c, rig)
    full, measured = brute_force(c, rig)
    assert plan.full_grid == full and len(plan) == measured
    assert len(plan) + sum(plan.left_out.values()) == full
    # every measured configuration is feasible, and none is measured twice
    reason, _ = classify(rig.kinematics, rig.geometry, rig.limits, plan.phi_i, plan.theta_i, plan.phi_o, plan.theta_o)
    assert np.all(reason == 0) and len(set(plan.grid_index.tolist())) == len(plan)
    if not iso and not rec:
        assert plan.left_out["symmetry"] == 0
    assert plan.left_out["max-zenith"] > 0 or (iso or rec)


def test_resolution_grid_counts_and_reasons():
    c = Campaign("t", grid=Grid(6, 80.0), isotropic=True, reciprocal=True)
    plan = make_plan(c, RIG)
    assert plan.full_grid == 6**4
    # isotropy leaves one azimuth difference per (θi, θo) pair: at most 6·6·6 classes
    assert len(plan) <= 6 * 6 * 6 and plan.left_out["symmetry"] > 0
    assert np.all(separation_deg(plan.phi_i, plan.theta_i, plan.phi_o, plan.theta_o) >= RIG.geometry.min_separation_deg)


@pytest.mark.parametrize("R,iso", [(4, False), (6, True), (8, False)])
def test_order_never_slower_than_lexicographic_and_above_the_bound(R, iso):
    plan = make_plan(Campaign("t", grid=Grid(R, 80.0), isotropic=iso, reciprocal=iso), RIG)
    lexicographic = np.argsort(plan.grid_index)
    naive = path_motion_s(RIG, plan.joints, lexicographic)
    ours = path_motion_s(RIG, plan.joints, np.arange(len(plan)))
    assert ours <= naive + 1e-9
    assert plan.estimate["motion_s"] == pytest.approx(ours)
    assert plan.estimate["lower_bound_total_s"] <= plan.estimate["total_s"] + 1e-9
    assert plan.estimate["naive_order_total_s"] == pytest.approx(naive + plan.estimate["capture_s"] + plan.estimate["references_s"])


def test_rig_limits_and_collisions_are_counted():
    from drivers.kinematics import CollisionRule

    # azimuths within ±90 and zeniths that cannot swing through the pole: half the sky is out of reach
    narrow = {n: replace(a, min_deg=-90.0, max_deg=90.0) if "azimuth" in n else replace(a, min_deg=0.0, park_deg=0.0)
              for n, a in RIG.axes.items()}
    rule = CollisionRule("both low", {"light_zenith": (60, 90), "detector_zenith": (60, 90)})
    rig = replace(RIG, axes=narrow, geometry=replace(RIG.geometry, collisions=(rule,)))
    plan = make_plan(Campaign("t", grid=Grid(6, 80.0)), rig)
    assert plan.left_out["joint-limits"] > 0 and plan.left_out["collision"] > 0


def test_empty_plan_when_nothing_is_reachable():
    rig = replace(RIG, geometry=replace(RIG.geometry, max_zenith_deg=1.0))
    plan = make_plan(Campaign("t", grid=Grid(3, 80.0)), rig)
    assert len(plan) == 0 and plan.left_out["max-zenith"] == 81 and plan.estimate["total_s"] == 0


def test_plan_cli_json_and_out(tmp_path, capsys):
    import json

    from acquisition.cli import main

    from .campaign_examples import CAMPAIGN

    camp = tmp_path / "c.toml"
    camp.write_text(CAMPAIGN)
    out = tmp_path / "plan.json"
    assert main(["plan", str(camp), "--rig", str(SIM_RIG), "--json", "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out)
    data = json.loads(out.read_text())
    assert summary["to_measure"] == len(data["configurations"]) > 0
    assert set(data["configurations"][0]["joints_deg"]) == set(RIG.axes)
    assert main(["plan", str(camp), "--rig", str(SIM_RIG)]) == 0
    text = capsys.readouterr().out
    assert "lower bound" in text and "left out: symmetry" in text
