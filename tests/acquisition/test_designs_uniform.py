"""acquisition.designs.uniform: the slides' grid of (φ, θ)² cell pairs or every combination of
explicit angle lists, in lexicographic order; an existing uniform campaign plans exactly as
before designs existed; its keys, matrix resolution and trade-off settings."""

import tomllib
from importlib import resources

import numpy as np
import pytest

from acquisition.campaign import Campaign, Grid, parse_campaign
from acquisition.designs import UniformDesign
from acquisition.planner import make_plan
from drivers.config import ConfigError
from drivers.kinematics import wrap_deg
from drivers.rig import parse_rig
from processing.geometry import HemisphereGrid

from .campaign_examples import CAMPAIGN

DEFAULTS = resources.files("acquisition") / "defaults"
RIG = parse_rig(tomllib.loads((DEFAULTS / "demo_rig.toml").read_text()), "demo_rig.toml")


def parse(text):
    return parse_campaign(tomllib.loads(text), "c.toml", text)


def test_a_uniform_design_still_needs_the_grid():
    with pytest.raises(ConfigError, match="c.toml: grid: is required"):
        parse(CAMPAIGN.replace("[grid]\nresolution = 4\nmax_zenith_deg = 80.0\n", '[design]\nkind = "uniform"\n'))


#: make_plan of the test CAMPAIGN (R = 4) and of the demo campaign (R = 8) on the demo rig, as
#: planned before designs existed: summary and a hash of the ordered configurations.
UNIFORM_BEFORE = [
    (CAMPAIGN, 256, {"symmetry": 208, "max-zenith": 0, "joint-limits": 0, "occlusion": 16, "collision": 0}, 32,
     72.07643094207555, "f9ce881b57923c9f"),
    ((DEFAULTS / "demo_campaign.toml").read_text(), 4096,
     {"symmetry": 3761, "max-zenith": 0, "joint-limits": 0, "occlusion": 80, "collision": 0}, 255, 261.1478715691906,
     "884cb6e1802523d8"),
]


@pytest.mark.parametrize("text,full,left_out,n,total_s,digest", UNIFORM_BEFORE)
def test_an_existing_uniform_campaign_plans_exactly_as_before(text, full, left_out, n, total_s, digest):
    import hashlib

    c = parse(text)
    plan = make_plan(c, RIG)
    s = plan.summary()
    assert "design" not in s and list(s["left_out"].items()) == list(left_out.items())
    assert (s["full_grid"], s["to_measure"]) == (full, n) and s["estimate_s"]["total_s"] == pytest.approx(total_s, rel=1e-12)
    h = hashlib.sha256(np.asarray(plan.grid_index, np.int64).tobytes() + np.asarray(plan.phi_i).tobytes()
                       + np.asarray(plan.theta_o).tobytes()).hexdigest()
    assert h[:16] == digest
    # a campaign built in Python keeps its fingerprint (a resumable folder stays resumable)
    from acquisition.campaign import Campaign, Grid

    assert Campaign("t", grid=Grid(4, 80.0)).fingerprint == "5851ab5ea852a48658e204019d109d5d91c2f63bd48836672103cc8bc8b0b2cc"


def test_a_resolution_gives_every_cell_pair_rows_of_incidence_first():
    campaign = Campaign("t", grid=Grid(3, 80.0))
    p_i, t_i, p_o, t_o, code = UniformDesign().configurations(campaign, None)
    cells = HemisphereGrid(3, np.radians(80.0))
    n = cells.size
    assert len(p_i) == n * n == 3**4 and code is None  # R⁴ pairs, none structurally empty
    phi, theta = (np.degrees(a) for a in cells.angles())
    k, m = np.divmod(np.arange(n * n), n)  # configuration k·N + m: ωi cell k, ωo cell m
    np.testing.assert_array_equal(t_i, theta[k])
    np.testing.assert_array_equal(t_o, theta[m])
    np.testing.assert_array_equal(p_i, wrap_deg(phi[k]))
    np.testing.assert_array_equal(p_o, wrap_deg(phi[m]))
    assert np.all((p_i > -180) & (p_i <= 180)) and np.all((t_i > 0) & (t_i < 80))


def test_explicit_lists_give_every_combination_in_their_order():
    grid = Grid(None, 80.0, theta_i_deg=(10.0, 20.0), phi_i_deg=(0.0,), theta_o_deg=(30.0,), phi_o_deg=(90.0, 270.0))
    p_i, t_i, p_o, t_o, code = UniformDesign().configurations(Campaign("t", grid=grid), None)
    assert code is None
    assert list(zip(p_i, t_i, p_o, t_o)) == [(0.0, 10.0, 90.0, 30.0), (0.0, 10.0, -90.0, 30.0),  # φ wrapped
                                             (0.0, 20.0, 90.0, 30.0), (0.0, 20.0, -90.0, 30.0)]


def test_its_keys_resolution_and_description():
    d = UniformDesign()
    gridded, listed = Campaign("t", grid=Grid(6, 75.0)), Campaign("t", grid=Grid(None, 80.0, (10.0,), (0.0,), (30.0,), (180.0,)))
    assert d.keys(gridded) == "[grid] resolution = 6, max_zenith_deg = 75"
    assert d.keys(listed) == "[grid] theta_i_deg, phi_i_deg, theta_o_deg, phi_o_deg"
    assert d.matrix_resolution(gridded) == 6 and d.matrix_resolution(listed) is None
    assert d.describe() is None and d.summary() is None  # gonio plan's lines and summary as before designs
    assert UniformDesign.parse(None, True, True) == d and d.kind == "uniform" and d.KEYS == ()
    assert UniformDesign.USES_GRID and UniformDesign.OWN_MATRIX == "standard"


def test_a_tradeoff_setting_is_a_grid_resolution():
    v = UniformDesign.study_variant(6, True, "isotropic+reciprocal")
    assert (v.tag, v.where, v.grid, v.design) == ("R6-isotropic+reciprocal", "R=6", ["resolution = 6"], [])
    assert UniformDesign.study_label(6) == "R = 6" and UniformDesign.study_point(6.0) == "R=6"
    assert UniformDesign.STUDY_VALUE == "resolution"
