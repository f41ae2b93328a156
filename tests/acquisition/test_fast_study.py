"""The fast study path against the simulated runner: the same readings, bit for bit."""

import dataclasses
import tomllib

import numpy as np
import pytest

from acquisition.campaign import parse_campaign
from acquisition.cli.demo import DEFAULTS
from acquisition.planner import make_plan
from acquisition.reduction.reduce import load_samples
from acquisition.run.journal import Journal
from acquisition.run.staged import run_campaign
from acquisition.study.fast_study import UnsupportedStudy, simulate_plan
from drivers.rig import parse_rig


def _demo(**reference):
    rig = parse_rig(tomllib.loads((DEFAULTS / "demo_rig.toml").read_text()), "demo_rig.toml")
    text = (DEFAULTS / "demo_campaign.toml").read_text().replace("resolution = 8", "resolution = 4")
    for key, value in reference.items():  # a denser reference cadence, so the small run has several
        text = text.replace(next(line for line in text.splitlines() if line.startswith(f"{key} =")), f"{key} = {value}")
    return parse_campaign(tomllib.loads(text), "demo_campaign.toml", text), rig


def _journal_readings(folder, kind):
    with Journal.open(folder) as j:
        rows = list(j.rows(kind))
    return np.array([np.ravel(r.readings) for r in rows]), np.array([r.t_start_s for r in rows])


@pytest.mark.parametrize("reference", [{"dark_every": 7, "white_every_s": 30}, {},
                                       {"dark_every": 1, "white_every_s": 5, "repeats": 2}])
def test_fast_path_equals_the_simulated_runner(tmp_path, reference):
    campaign, rig = _demo(**reference)
    if reference.get("dark_every") == 1:  # the lamp warms up again after every dark; no symmetry: more moves
        rig = dataclasses.replace(rig, light=dataclasses.replace(
            rig.light, options={**rig.light.options, "warmup_deficit": 0.05, "warmup_tau_s": 20.0}))
        campaign = dataclasses.replace(campaign, isotropic=False, reciprocal=False,
                                       grid=dataclasses.replace(campaign.grid, resolution=3))
    plan = make_plan(campaign, rig)
    assert 20 < len(plan) < 600
    run = run_campaign(campaign, rig, tmp_path / "run", simulate=True, plan=plan)
    slow = load_samples(run.folder)
    fast = simulate_plan(plan)
    np.testing.assert_array_equal(fast.t_s, slow.t_s)
    np.testing.assert_array_equal(fast.theta_i, slow.theta_i)
    np.testing.assert_array_equal(fast.phi_o, slow.phi_o)
    samples, _ = _journal_readings(run.folder, "sample")
    np.testing.assert_array_equal(fast.readings, samples)
    whites, t_w = _journal_readings(run.folder, "white")
    np.testing.assert_array_equal(fast.whites.t_s, t_w)
    np.testing.assert_array_equal(fast.whites.value, whites.mean(axis=1))
    if reference:
        assert len(t_w) > 2  # the cadence decided from the clock, mid-run too
        darks, t_d = _journal_readings(run.folder, "dark")
        assert len(t_d) > 2
        np.testing.assert_array_equal(fast.darks.t_s, t_d)
        np.testing.assert_array_equal(fast.darks.value, darks.mean(axis=1))
    np.testing.assert_array_equal(fast.brdf.valid, slow.brdf.valid)
    np.testing.assert_array_equal(fast.brdf.f_r, slow.brdf.f_r)  # NaN where invalid, equal as arrays
    np.testing.assert_array_equal(fast.brdf.sigma, slow.brdf.sigma)
    assert fast.hardware_s == run.hardware_s
    assert (fast.isotropic, fast.reciprocal) == (campaign.isotropic, campaign.reciprocal)


def test_dark_corrected_detectors_take_no_darks():
    campaign, rig = _demo()
    rig = dataclasses.replace(rig, detector=dataclasses.replace(rig.detector, options={"dark_corrected": True}))
    fast = simulate_plan(make_plan(campaign, rig))
    assert fast.darks is None and np.all(np.isfinite(fast.brdf.f_r[fast.brdf.valid]))


def test_what_only_the_runner_simulates_is_refused():
    campaign, rig = _demo()
    plan = make_plan(dataclasses.replace(campaign, white_mode="calibration"), rig)
    with pytest.raises(UnsupportedStudy, match="white_mode"):
        simulate_plan(plan)
    plan = make_plan(dataclasses.replace(campaign, white_every_s=0.0), rig)
    with pytest.raises(ValueError, match="no white reference"):
        simulate_plan(plan)
