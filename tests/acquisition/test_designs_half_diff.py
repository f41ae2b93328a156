"""acquisition.designs.half_diff: half-diff cell centres ([design] kind = "half-diff") parsed,
through the one planner, a simulated run and its processing. (The uniform grid:
test_designs_uniform.py; what every design supplies: test_designs_base.py.)"""

import json
import tomllib
from importlib import resources

import numpy as np
import pytest

from acquisition.campaign import load_campaign, parse_campaign
from acquisition.cli import main
from acquisition.designs import HalfDiffDesign, UniformDesign, half_diff_cell_angles, half_diff_configurations
from acquisition.planner import PLAN_REASONS, make_plan
from drivers.config import ConfigError
from drivers.kinematics import directions, wrap_deg
from drivers.rig import parse_rig
from processing.geometry import HemisphereGrid, half_diff_angles

from .campaign_examples import CAMPAIGN

DEFAULTS = resources.files("acquisition") / "defaults"
RIG = parse_rig(tomllib.loads((DEFAULTS / "demo_rig.toml").read_text()), "demo_rig.toml")

HALF_DIFF = """
[campaign]
name = "hd-test"
seed = 1

[design]
kind = "half-diff"
theta_h_steps = 8
theta_d_steps = 8
phi_d_steps = 8

[grid]
max_zenith_deg = 80.0

[symmetry]
isotropic = true
reciprocal = true

[capture]
exposures_s = [0.02]
repeats = 3

[reference]
dark_every = 50
white_every_s = 600
white_config_deg = [0.0, 10.0, 180.0, 30.0]
"""


def write(tmp_path, text, name="campaign.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def parse(text):
    return parse_campaign(tomllib.loads(text), "c.toml", text)


def test_a_half_diff_design_parses_and_needs_no_grid_resolution(tmp_path):
    c = load_campaign(write(tmp_path, HALF_DIFF))
    assert c.design == HalfDiffDesign("half-diff", 8, 8, 8, 1) and c.grid.max_zenith_deg == 80.0
    no_grid = parse(HALF_DIFF.replace("[grid]\nmax_zenith_deg = 80.0\n", ""))
    assert no_grid.grid.max_zenith_deg == 90.0 and no_grid.design.size == 512
    aniso = parse(HALF_DIFF.replace("isotropic = true", "isotropic = false").replace("phi_d_steps = 8",
                                                                                  "phi_d_steps = 8\nphi_h_steps = 4"))
    assert aniso.design.phi_h_steps == 4 and aniso.design.size == 4 * 512
    # the uniform design is the grid, as before: same campaign, same fingerprint
    plain = parse(CAMPAIGN)
    assert plain.design == UniformDesign() == parse(CAMPAIGN.replace("[grid]", '[design]\nkind = "uniform"\n\n[grid]')).design
    assert plain.fingerprint == parse(CAMPAIGN).fingerprint


BAD = [
    ('kind = "half-diff"', 'kind = "sobol"', "c.toml: design.kind: expected one of 'uniform', 'half-diff'"),
    ('kind = "half-diff"', 'kind = 3', "c.toml: design.kind: expected a string"),
    ("theta_h_steps = 8\n", "", "c.toml: design.theta_h_steps: is required"),
    ("theta_d_steps = 8", "theta_d_steps = 0", "c.toml: design.theta_d_steps: must lie in [1, 256]"),
    ("phi_d_steps = 8", "phi_d_steps = 7", "c.toml: design.phi_d_steps: must be even with [symmetry] reciprocal = true"),
    ("phi_d_steps = 8", "phi_d_steps = 8\nphi_h_steps = 4", "c.toml: design.phi_h_steps: applies to anisotropic samples"),
    ("isotropic = true", "isotropic = false", "c.toml: design.phi_h_steps: is required: the sample is not isotropic"),
    ("phi_d_steps = 8", "phi_d_steps = 8\nsteps = 4", "c.toml: design.steps: unknown key"),
    ("max_zenith_deg = 80.0", "resolution = 8", 'c.toml: grid.resolution: does not apply with [design] kind = "half-diff"'),
    ("max_zenith_deg = 80.0", "theta_i_deg = [10]", "c.toml: grid.theta_i_deg: does not apply"),
    ("max_zenith_deg = 80.0", "max_zenith_deg = 95.0", "c.toml: grid.max_zenith_deg: must lie in (0, 90]"),
    ('kind = "half-diff"', 'kind = "uniform"', 'c.toml: design.theta_h_steps: applies to kind = "half-diff"'),
]


@pytest.mark.parametrize("old,new,message", BAD)
def test_design_errors_are_one_line_naming_the_file_and_key(old, new, message):
    assert old in HALF_DIFF
    with pytest.raises(ConfigError) as e:
        parse(HALF_DIFF.replace(old, new, 1))
    assert message in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize("reciprocal", [False, True])
def test_the_configurations_are_the_half_diff_cell_centres(reciprocal):
    d = HalfDiffDesign("half-diff", 6, 5, 8, 3)
    p_i, t_i, p_o, t_o, code = half_diff_configurations(d, 70.0, reciprocal)
    assert len(p_i) == d.size == 6 * 5 * 8 * 3
    th, ph, td, pd = half_diff_cell_angles(d)
    assert np.allclose(np.unique(th), HemisphereGrid(6, np.pi / 2, "sqrt").theta_centers)
    assert np.allclose(np.unique(td), HemisphereGrid(5, np.pi / 2).theta_centers)
    assert np.allclose(np.unique(pd), (np.arange(8) + 0.5) * 2 * np.pi / 8)
    assert np.allclose(np.unique(ph), (np.arange(3) + 0.5) * 2 * np.pi / 3)
    # round trip: the half-diff angles of each configuration are its cell's centre
    up = code != 1  # above the horizon (directions() is of the upper hemisphere)
    h_t, h_p, d_t, d_p = half_diff_angles(directions(p_i, t_i), directions(p_o, t_o))
    assert np.allclose(h_t[up], th[up], atol=1e-9) and np.allclose(d_t[up], td[up], atol=1e-9)
    assert np.allclose(wrap_deg(np.degrees(h_p - ph))[up], 0, atol=1e-7)
    assert np.allclose(wrap_deg(np.degrees(d_p - pd))[up], 0, atol=1e-7)
    # the structurally empty ones, by their reason
    assert np.all((t_i[code == 1] >= 90) | (t_o[code == 1] >= 90))
    beyond = code == 2
    assert np.all(((t_i[beyond] > 70) | (t_o[beyond] > 70)) & (t_i[beyond] < 90) & (t_o[beyond] < 90))
    assert np.all((t_i[code == 0] <= 70 + 1e-9) & (t_o[code == 0] <= 70 + 1e-9))
    assert (code == 1).any() and beyond.any() and (code == 0).any()


def test_plan_counts_add_up_to_the_full_design_and_fold_phi_d():
    c = parse(HALF_DIFF)
    plan = make_plan(c, RIG)
    assert plan.full_grid == c.design.size == 512
    assert len(plan) + sum(plan.left_out.values()) == plan.full_grid
    assert set(plan.left_out) == {"symmetry"} | set(PLAN_REASONS[1:])
    *_, code = half_diff_configurations(c.design, 80.0, True)
    assert plan.left_out["below-horizon"] == int(np.sum(code == 1)) > 0
    assert plan.left_out["beyond-zenith-limit"] == int(np.sum(code == 2)) > 0
    # reciprocity: one of each pair (φd, φd + 180°) is measured, the φd < 180° one where feasible
    assert plan.left_out["symmetry"] == len(plan)
    cell_phi_d = (plan.grid_index // 8) % 8
    assert np.all(cell_phi_d < 4)
    # grid_index: the position in the full design
    p_i, t_i, p_o, t_o, _ = half_diff_configurations(c.design, 80.0, True)
    assert np.allclose(plan.theta_i, t_i[plan.grid_index]) and np.allclose(plan.phi_o, p_o[plan.grid_index])
    assert len(np.unique(plan.grid_index)) == len(plan)
    s = plan.summary()
    assert s["design"]["kind"] == "half-diff" and s["design"]["max_zenith_deg"] == 80.0
    # without reciprocity every cell pair above the horizon is its own class
    plain = make_plan(parse(HALF_DIFF.replace("reciprocal = true", "reciprocal = false")), RIG)
    assert plain.left_out["symmetry"] == 0 and len(plain) == 2 * len(plan)


def test_gonio_plan_shows_the_design_and_the_counts(tmp_path, capsys):
    rig = tmp_path / "rig.toml"
    rig.write_text((DEFAULTS / "demo_rig.toml").read_text())
    assert main(["plan", str(write(tmp_path, HALF_DIFF)), "--rig", str(rig)]) == 0
    out = capsys.readouterr().out
    assert "design: half-diff cell centres, θh 8 (√-spaced) × θd 8 × φd 8 (φh = 0: isotropic), zenith limit 80 deg" in out
    assert "configurations in the full design       512" in out
    assert "left out: below-horizon" in out and "left out: beyond-zenith-limit" in out
    assert main(["plan", str(write(tmp_path, HALF_DIFF)), "--rig", str(rig), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["full_grid"] == 512 and s["to_measure"] + sum(s["left_out"].values()) == 512


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    """The demo rig's glossy Cook–Torrance measured twice, simulated: the small half-diff
    design above and the demo's uniform R = 8 grid (no fewer configurations), each processed."""
    from acquisition.products.process import ProcessSettings, process_folder
    from acquisition.run.staged import run_campaign

    from ..folders import copy_of, simulated_demo_folder

    out = {}
    folder = tmp_path_factory.mktemp("half-diff") / "run"
    result = run_campaign(parse(HALF_DIFF), RIG, folder, simulate=True)
    out["half-diff"] = (folder, result, process_folder(folder, ProcessSettings(terms=4)))
    folder = copy_of(simulated_demo_folder(tmp_path_factory), tmp_path_factory.mktemp("uniform") / "run")
    result = run_campaign(parse((DEFAULTS / "demo_campaign.toml").read_text()), RIG, folder, simulate=True)  # resumes: nothing left
    out["uniform"] = (folder, result, process_folder(folder, ProcessSettings(terms=4)))
    return out


def test_a_simulated_half_diff_run_is_processed_and_beats_a_uniform_grid(two_runs):
    from acquisition.run.journal import Journal

    folder, result, summary = two_runs["half-diff"]
    plan = make_plan(parse(HALF_DIFF), RIG)
    assert result.samples_done == result.samples_planned == len(plan)
    # the journal's config_index is the position in the full design, and the row its configuration
    p_i, t_i, p_o, t_o, _ = half_diff_configurations(parse(HALF_DIFF).design, 80.0, True)
    with Journal.open(folder) as j:
        rows = [r for r in j.rows() if r.kind == "sample"]
    assert sorted(r.config_index for r in rows) == sorted(int(g) for g in plan.grid_index)
    for r in rows[:20]:
        assert (r.phi_i, r.theta_i, r.phi_o, r.theta_o) == pytest.approx(
            (p_i[r.config_index], t_i[r.config_index], p_o[r.config_index], t_o[r.config_index]), abs=1e-9)
    # gonio process: the matrix resolution defaults to theta_h_steps; it chooses half-diff
    assert summary["resolution"] == 8 and summary["samples"] == len(plan)
    f, u = summary["factorization"], two_runs["uniform"][2]["factorization"]
    assert f["parametrization"] == "half-diff"
    n_hd, n_u = result.samples_done, two_runs["uniform"][1].samples_done
    said = (f"half-diff design: {n_hd} configurations, error at its samples {f['sample_error']:.3g} "
            f"({f['parametrization']}, {f['fit']}); uniform R = 8 grid: {n_u} configurations, "
            f"{u['sample_error']:.3g} ({u['parametrization']}, {u['fit']})")
    assert n_hd <= n_u and f["sample_error"] < u["sample_error"], said
    # and each representation at the other's samples (neither fitted there): the design's still wins
    pytest.importorskip("OpenEXR")
    from acquisition.reduction.reduce import load_samples
    from processing.textures import TextureBRDF

    def at(brdf_of, samples_of):
        s = load_samples(two_runs[samples_of][0])
        ok = s.brdf.valid
        got = TextureBRDF.from_files(two_runs[brdf_of][0] / "products" / "textures.exr").eval(
            directions(s.phi_i[ok], s.theta_i[ok]), directions(s.phi_o[ok], s.theta_o[ok]))
        return float(np.linalg.norm(got - s.brdf.f_r[ok]) / np.linalg.norm(s.brdf.f_r[ok]))

    cross_hd, cross_u = at("half-diff", "uniform"), at("uniform", "half-diff")
    assert cross_hd < cross_u, (f"{said}; the design's textures at the grid's samples {cross_hd:.3g}, "
                                f"the grid's textures at the design's samples {cross_u:.3g}")


def test_gonio_process_on_a_design_folder(two_runs, tmp_path, capsys):
    import shutil

    copy = tmp_path / "run"
    shutil.copytree(two_runs["half-diff"][0], copy, ignore=shutil.ignore_patterns("products"))
    assert main(["process", str(copy), "--terms", "2"]) == 0
    assert "half-diff" in capsys.readouterr().out
    assert json.loads((copy / "products" / "manifest.json").read_text())["summary"]["resolution"] == 8


def test_gonio_run_runs_a_design(tmp_path, capsys):
    rig = tmp_path / "rig.toml"
    rig.write_text((DEFAULTS / "demo_rig.toml").read_text())
    small = HALF_DIFF.replace("theta_h_steps = 8", "theta_h_steps = 3").replace("theta_d_steps = 8", "theta_d_steps = 3") \
        .replace("phi_d_steps = 8", "phi_d_steps = 4").replace("repeats = 3", "repeats = 1")
    campaign = write(tmp_path, small)
    n = len(make_plan(parse(small), RIG))
    assert main(["run", str(campaign), "--rig", str(rig), "--out", str(tmp_path / "run"), "--simulate"]) == 0
    assert f"{n}/{n} samples" in capsys.readouterr().out
    assert main(["run", str(campaign), "--rig", str(rig), "--out", str(tmp_path / "run"), "--simulate"]) == 0
    assert f"{n}/{n} samples" in capsys.readouterr().out and n > 0  # resumed: nothing left to do
