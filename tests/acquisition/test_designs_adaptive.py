"""acquisition.designs.adaptive: the adaptive design's keys (each bad one named, the budget
required, none beside another kind), its defaults and summary, and its pilot configurations
(the retro-reflection line and the specular plane; several azimuths for an anisotropic sample)."""

import tomllib

import numpy as np
import pytest

from acquisition.campaign import parse_campaign
from acquisition.designs import adaptive
from acquisition.planner import make_plan
from drivers.config import ConfigError
from drivers.rig import load_rig

from .test_adaptive_stages import CAMPAIGN, DEMO_RIG, campaign


@pytest.fixture(scope="module")
def rig():
    return load_rig(DEMO_RIG)


# -- parsing ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("extra, key, what", [
    ("target_error = 1.5", "target_error", "(0, 1)"),
    ("first_stage_fraction = 2", "first_stage_fraction", "(0, 1]"),
    ("pilot_azimuths = 4", "pilot_azimuths", "anisotropic"),
    ("theta_h_steps = 8", "theta_h_steps", "half-diff"),
    ("stage_fraction = 0", "stage_fraction", "(0, 1]"),
    ("prior = \"phong\"", "prior", "cook-torrance"),
    ("budget = 1", "budget", "unknown key"),
])
def test_bad_adaptive_keys_are_named(extra, key, what):
    import re

    with pytest.raises(ConfigError, match=rf"design\.{key}.*{re.escape(what)}"):
        campaign(extra=extra)


def test_budget_is_required_and_positive():
    text = CAMPAIGN.format(budget=1, extra="").replace("budget_h = 1\n", "")
    with pytest.raises(ConfigError, match=r"design\.budget_h.*required"):
        parse_campaign(tomllib.loads(text), "a.toml", text)
    with pytest.raises(ConfigError, match=r"design\.budget_h.*\(0, 1000\]"):
        campaign(budget=0)


def test_adaptive_keys_beside_other_kinds_are_refused():
    text = CAMPAIGN.format(budget=1, extra="").replace('kind = "adaptive"', 'kind = "half-diff"\ntheta_h_steps = 4\n'
                                                       'theta_d_steps = 4\nphi_d_steps = 4')
    with pytest.raises(ConfigError, match=r"design\.budget_h.*adaptive"):
        parse_campaign(tomllib.loads(text), "a.toml", text)


def test_defaults_and_summary():
    c = campaign(budget=0.5)
    d = c.design
    assert (d.kind, d.budget_h, d.target_error, d.pilot_steps, d.pilot_azimuths, d.prior) == \
        ("adaptive", 0.5, None, 8, 1, "cook-torrance")
    assert d.summary()["budget_h"] == 0.5 and "0.5 planned h" in d.describe()
    aniso = parse_campaign(tomllib.loads(t := CAMPAIGN.format(budget=1, extra="").replace("isotropic = true",
                                                                                           "isotropic = false")), "a", t)
    assert aniso.design.pilot_azimuths == 2


def test_a_zenith_limit_below_the_separation_puts_the_retro_points_past_the_pole_never_below_zero(rig):
    from drivers.kinematics import directions

    sep = rig.geometry.min_separation_deg + adaptive.RETRO_MARGIN_DEG
    zmax = 0.75 * sep  # t + sep never fits; t - sep < 0 for every pilot zenith t
    text = CAMPAIGN.format(budget=1, extra="").replace("max_zenith_deg = 80.0", f"max_zenith_deg = {zmax!r}")
    p_i, t_i, p_o, t_o, _ = adaptive.pilot_configurations(parse_campaign(tomllib.loads(text), "a", text), rig)
    assert np.all(t_o >= 0) and np.all(t_o <= zmax) and np.all(t_i <= zmax)
    t = np.linspace(0.0, zmax, 8)
    n_retro = int(np.sum(np.abs(t - sep) <= zmax))  # the retro line comes first: the pilot zeniths where it fits
    assert n_retro > 0
    gap = np.degrees(np.arccos(np.clip(np.sum(directions(p_i, t_i) * directions(p_o, t_o), axis=-1), -1, 1)))
    np.testing.assert_allclose(gap[:n_retro], sep, atol=1e-6)  # arccos near 1: ~1e-8 rad of float64


def test_anisotropic_pilot_takes_several_azimuths(rig):
    text = CAMPAIGN.format(budget=1, extra="pilot_azimuths = 3").replace("isotropic = true", "isotropic = false")
    plan = make_plan(parse_campaign(tomllib.loads(text), "a", text), rig)
    assert sorted(set(np.round(np.mod(plan.phi_i, 180.0), 9))) == [0.0, 60.0, 120.0]
