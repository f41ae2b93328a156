"""The random design (acquisition/designs/random_uniform.py): ωi and ωo uniform in solid angle,
parsed, planned, run, processed and studied through the same method registry as every design."""

import json
import math
import tomllib
from importlib import resources

import numpy as np
import pytest

from acquisition.campaign import parse_campaign
from acquisition.cli import main
from acquisition.designs import DESIGN_KINDS
from acquisition.designs.random_uniform import RandomDesign
from acquisition.methods import METHODS, method_for
from acquisition.planner import make_plan
from drivers.config import ConfigError
from drivers.rig import parse_rig

DEFAULTS = resources.files("acquisition") / "defaults"
RIG = parse_rig(tomllib.loads((DEFAULTS / "demo_rig.toml").read_text()), "demo_rig.toml")

RANDOM = """
[campaign]
name = "random-test"
seed = 3

[design]
kind = "random"
count = {count}

[grid]
max_zenith_deg = 80.0

[symmetry]
isotropic = {isotropic}
reciprocal = true

[capture]
exposures_s = [0.02]
repeats = 2

[reference]
dark_every = 50
white_every_s = 600
white_config_deg = [0.0, 10.0, 180.0, 30.0]
"""


def random_campaign(count=200, isotropic=True, seed=3, path="random.toml"):
    text = RANDOM.format(count=count, isotropic=str(isotropic).lower()).replace("seed = 3", f"seed = {seed}")
    return parse_campaign(tomllib.loads(text), path, text)


def test_it_is_a_design_kind_with_a_method_for_every_scan():
    assert "random" in DESIGN_KINDS
    assert {("random", "stop-and-go"), ("random", "fly")} <= set(METHODS)
    c = random_campaign()
    assert c.design == RandomDesign("random", 200)
    method = method_for(c)
    assert not method.staged and method.reconstruction == "scattered"  # no matrix of its own


@pytest.mark.parametrize("edit,message", [
    ("count = 200", "random.toml: design.count: is required"),
    ("count = 0", "random.toml: design.count: must lie in [1, 10,000,000]"),
    ("count = 200\ntheta_h_steps = 8", 'random.toml: design.theta_h_steps: applies to kind = "half-diff", not kind = "random"'),
    ("count = 200\nbudget_h = 1.0", 'random.toml: design.budget_h: applies to kind = "adaptive", not kind = "random"'),
])
def test_bad_keys_are_one_line_naming_the_file_and_key(edit, message):
    text = RANDOM.format(count=200, isotropic="true")
    text = text.replace("count = 200", "" if edit == "count = 200" else edit)
    with pytest.raises(ConfigError) as err:
        parse_campaign(tomllib.loads(text), "random.toml", text)
    assert str(err.value).startswith(message) and "\n" not in str(err.value)


def test_a_half_diff_key_beside_it_names_the_design_it_belongs_to():
    text = RANDOM.format(count=10, isotropic="true").replace('kind = "random"', 'kind = "half-diff"')
    with pytest.raises(ConfigError, match=r'design.count: applies to kind = "random", not kind = "half-diff"'):
        parse_campaign(tomllib.loads(text), "hd.toml", text)


def test_both_directions_are_uniform_in_solid_angle_within_the_zenith_limit():
    n = 40_000
    c = random_campaign(count=n, isotropic=False)
    p_i, t_i, p_o, t_o, structural = c.design.configurations(c, RIG)
    assert structural is None and len(t_i) == n
    cos_max = math.cos(math.radians(80.0))
    for theta, phi in ((t_i, p_i), (t_o, p_o)):
        assert theta.min() >= 0.0 and theta.max() <= 80.0
        mu = np.cos(np.radians(theta))
        # uniform in solid angle: cos θ uniform on [cos θmax, 1] (mean and variance of a uniform)
        mean, var = (1 + cos_max) / 2, (1 - cos_max) ** 2 / 12
        assert abs(mu.mean() - mean) < 5 * math.sqrt(var / n)
        assert abs(mu.var() - var) < 5 * var * math.sqrt(0.8 / n)  # the variance of a uniform's sample variance
        counts, _ = np.histogram(np.mod(phi, 360.0), bins=12, range=(0, 360))
        assert np.all(np.abs(counts - n / 12) < 5 * math.sqrt(n / 12))
    assert abs(np.corrcoef(t_i, t_o)[0, 1]) < 5 / math.sqrt(n)  # independent


def test_an_isotropic_sample_is_drawn_at_phi_i_zero_and_the_seed_decides():
    c = random_campaign(count=500)
    p_i, t_i, p_o, t_o, _ = c.design.configurations(c, RIG)
    assert np.all(p_i == 0.0)
    again = c.design.configurations(c, RIG)
    np.testing.assert_array_equal(t_o, again[3])  # the same campaign draws the same configurations
    other = random_campaign(count=500, seed=4)
    assert not np.array_equal(t_o, other.design.configurations(other, RIG)[3])


def test_it_plans_through_the_one_planner_and_gonio_plan_describes_it(tmp_path, capsys):
    c = random_campaign(count=300)
    plan = make_plan(c, RIG)
    assert 0 < len(plan) <= 300 and plan.full_grid == 300
    assert sum(plan.left_out.values()) + len(plan) == 300  # each drawn configuration measured or left out by a reason
    assert plan.summary()["design"] == {"kind": "random", "count": 300, "max_zenith_deg": 80.0}
    f = tmp_path / "random.toml"
    f.write_text(c.text)
    rig = tmp_path / "rig.toml"
    rig.write_text((DEFAULTS / "demo_rig.toml").read_text())
    assert main(["plan", str(f), "--rig", str(rig)]) == 0
    out = capsys.readouterr().out
    assert "design: random: 300 configurations, ωi and ωo uniform in solid angle" in out
    measured = [line for line in out.splitlines() if line.strip().startswith("to measure")]
    assert len(measured) == 1 and int(measured[0].split()[-1].replace(",", "")) == len(plan)


def test_a_random_campaign_runs_simulated_and_processes_from_its_scattered_samples(tmp_path):
    from acquisition.products.process import ProcessSettings, process_folder
    from acquisition.run.staged import run_campaign

    c = random_campaign(count=120)
    result = run_campaign(c, RIG, tmp_path / "run", simulate=True)
    assert result.samples_done == result.samples_planned == len(make_plan(c, RIG))
    summary = process_folder(tmp_path / "run", ProcessSettings(merl_shape=None, resolution=8, terms=2))
    products = summary["products"]
    assert "reconstruction" in products and "reference reconstruction" not in products, json.dumps(products)[:300]
    assert (tmp_path / "run" / "products" / "textures.exr").exists()


def test_gonio_tradeoff_studies_it_as_a_baseline_beside_the_grid():
    from acquisition.study.tradeoff import parse_counts, setting_label, tradeoff_study

    assert parse_counts("2000, 500,500") == (500, 2000)
    with pytest.raises(ValueError, match="--random-counts '0,5': 0 is outside"):
        parse_counts("0,5")
    text = (DEFAULTS / "demo_campaign.toml").read_text()
    campaign = parse_campaign(tomllib.loads(text), "demo_campaign.toml", text)
    rows = tradeoff_study(campaign, RIG, (4,), symmetry="declared", random_counts=(150,), validation=2000)
    assert [(r.design, r.resolution) for r in rows] == [("uniform", 4), ("random", 150)]
    r = rows[1]
    assert r.simulated and r.samples > 0 and setting_label(r).startswith("random, 150 configurations")
    assert math.isnan(r.error)  # no matrix of its own: scored by the reconstruction from its samples
    assert 0 < r.scattered_error < 1 and math.isfinite(r.error_estimate)
