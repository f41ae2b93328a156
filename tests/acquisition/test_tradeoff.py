"""The acquisition trade-off: planned hours against the reconstruction error."""

import argparse
import contextlib
import dataclasses
import io
import json
import math
import re
import tomllib

import numpy as np
import pytest

from acquisition.campaign import parse_campaign
from acquisition.cli.demo import DEFAULTS
from acquisition.cli.report import add_parsers, cmd_tradeoff
from acquisition.study.tradeoff import (
    _simulate,
    parse_half_diff_steps,
    parse_resolutions,
    tradeoff_study,
)
from acquisition.study.tradeoff_output import tradeoff_table, write_tradeoff
from drivers.rig import dump_rig, parse_rig

#: A smooth sample: a broad modified-Phong lobe, whose bilinear interpolation error falls
#: steadily with the grid step (unlike a glossy lobe, which a coarse grid can miss).
SMOOTH = {"model": "ModifiedPhong", "kd": 0.3, "ks": 0.4, "exponent": 2.0, "seed": 1}


def _demo():
    rig = parse_rig(tomllib.loads((DEFAULTS / "demo_rig.toml").read_text()), "demo_rig.toml")
    text = (DEFAULTS / "demo_campaign.toml").read_text()
    return parse_campaign(tomllib.loads(text), "demo_campaign.toml", text), rig


@pytest.fixture(scope="module")
def study():
    campaign, rig = _demo()
    assert campaign.isotropic and campaign.reciprocal
    rig = dataclasses.replace(rig, sample=SMOOTH)
    lines = []
    rows = tradeoff_study(campaign, rig, (3, 6), max_samples=300, progress=lines.append)
    return rows, lines


def test_one_row_per_setting_with_hours_growing_with_resolution(study):
    rows, lines = study
    assert [(r.resolution, r.symmetry) for r in rows] == [(3, "isotropic+reciprocal"), (6, "isotropic+reciprocal"),
                                                          (3, "none"), (6, "none")]
    by = {(r.resolution, r.symmetry): r for r in rows}
    for sym in ("isotropic+reciprocal", "none"):
        assert by[6, sym].hours > by[3, sym].hours > 0
        assert by[6, sym].configurations > by[3, sym].configurations
    for R in (3, 6):  # the symmetry reduction is what saves the hours
        assert by[R, "none"].configurations > by[R, "isotropic+reciprocal"].configurations
    # progress: a line before each setting, and a result line after each simulated one
    assert sum(line.startswith("[") for line in lines) == 4
    assert sum("on the validation set" in line and "on the reference grid" in line for line in lines) == 3


def test_error_falls_with_resolution_for_a_smooth_sample(study):
    rows, _ = study
    by = {(r.resolution, r.symmetry): r for r in rows}
    sym = "isotropic+reciprocal"
    assert by[3, sym].simulated and by[6, sym].simulated
    # discretization dominates (the noise is ~1e-4): halving the step must cut the error clearly
    assert by[6, sym].error < 0.6 * by[3, sym].error
    assert by[6, sym].error < 0.2
    for r in (by[3, sym], by[6, sym], by[3, "none"]):
        assert r.cell_error < 0.01 < r.error  # the noise level sits far below the interpolation error
        assert r.coverage > 0.99
        assert r.samples > 0 and math.isfinite(r.simulated_hours)
    # the same cells measured directly or filled from symmetric ones: the same error within noise
    assert by[3, "none"].error == pytest.approx(by[3, sym].error, rel=0.02)


def test_settings_over_the_budget_are_planned_but_not_simulated(study):
    rows, lines = study
    r = next(r for r in rows if (r.resolution, r.symmetry) == (6, "none"))
    assert not r.simulated and r.configurations > 300 and r.hours > 0
    assert math.isnan(r.error) and "simulation budget" in r.note
    assert any("planned only" in line for line in lines)


def test_tradeoff_files_table_and_plot(study, tmp_path):
    rows, _ = study
    files = write_tradeoff(rows, tmp_path / "out", title="smooth", reference_resolution=24)
    assert [f.name for f in files] == ["tradeoff.md", "tradeoff.png", "tradeoff.json"]
    assert (tmp_path / "out" / "tradeoff.png").read_bytes().startswith(b"\x89PNG")
    md = (tmp_path / "out" / "tradeoff.md").read_text()
    table = [line for line in md.splitlines() if re.match(r"\| uniform \| stop-and-go \| \d+ \|", line)]
    assert len(table) == len(rows)
    assert "![planned hours against reconstruction error](tradeoff.png)" in md
    assert "> note: R = 6, symmetry none: not drawn" in md  # the unsimulated setting, said so
    assert not re.search(r"\b(nan|inf)\b", md)
    data = json.loads((tmp_path / "out" / "tradeoff.json").read_text())
    assert len(data["rows"]) == len(rows) and data["rows"][-1]["error"] is None  # JSON null, never NaN


@pytest.mark.parametrize("text", ["4;6", "4,,6", "", "a,4", "4.5", "1", "65", " , "])
def test_bad_resolution_lists_are_value_errors(text):
    with pytest.raises(ValueError, match=r"--resolutions"):
        parse_resolutions(text)


def test_resolution_lists_parse_sorted_and_unique():
    assert parse_resolutions("8, 4,6,4") == (4, 6, 8)


def _parser():
    parser = argparse.ArgumentParser(prog="gonio")
    add_parsers(parser.add_subparsers(dest="command"))
    return parser


def test_cmd_tradeoff_rejects_bad_input_with_value_errors(tmp_path):
    campaign = tmp_path / "c.toml"
    campaign.write_text((DEFAULTS / "demo_campaign.toml").read_text())
    rig = tmp_path / "rig.toml"
    rig.write_text((DEFAULTS / "demo_rig.toml").read_text())
    args = _parser().parse_args(["tradeoff", str(campaign), "--rig", str(rig), "--resolutions", "4;6"])
    with pytest.raises(ValueError, match="comma-separated integers"):
        cmd_tradeoff(args)
    args = _parser().parse_args(["tradeoff", str(tmp_path / "missing.toml"), "--rig", str(rig)])
    with pytest.raises(ValueError, match="no such campaign file"):
        cmd_tradeoff(args)
    # numeric flags out of range are refused as the command line is read: one line, exit 2
    from acquisition.cli import main

    for flag, value in (("--max-samples", "0"), ("--validation-pairs", "10")):
        with contextlib.redirect_stderr(io.StringIO()) as err:
            assert main(["tradeoff", str(campaign), "--rig", str(rig), flag, value]) == 2
        lines = err.getvalue().strip().splitlines()
        assert len(lines) == 1 and f"{flag}: expected an integer" in lines[0] and value in lines[0], lines


def test_cmd_tradeoff_end_to_end(tmp_path, capsys):
    campaign, rig = _demo()
    c = tmp_path / "c.toml"
    c.write_text(campaign.text)
    r = tmp_path / "rig.toml"
    r.write_text(dump_rig(dataclasses.replace(rig, sample=SMOOTH)))
    args = _parser().parse_args(["tradeoff", str(c), "--rig", str(r), "--resolutions", "3", "--symmetry", "declared",
                                 "--validation-pairs", "2000", "--out", str(tmp_path / "out")])
    assert cmd_tradeoff(args) == 0
    assert json.loads((tmp_path / "out" / "tradeoff.json").read_text())["validation_pairs"] == 2000
    out, err = capsys.readouterr()
    assert "[1/1] R = 3, symmetry isotropic+reciprocal" in err  # progress on stderr
    assert re.search(r"^\| uniform \| stop-and-go \| 3 \| isotropic\+reciprocal \|", out, flags=re.M)  # the table on stdout
    assert (tmp_path / "out" / "tradeoff.png").stat().st_size > 1000


def test_report_command_is_registered_by_add_parsers(tmp_path):
    args = _parser().parse_args(["report", str(tmp_path)])
    assert args.func.__name__ == "cmd_report"
    with pytest.raises(ValueError, match="run `gonio process"):
        args.func(args)


def test_tradeoff_without_matplotlib_writes_table_and_json(study, tmp_path, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "matplotlib" else real(name, *a))
    rows, _ = study
    files = write_tradeoff(rows, tmp_path, title="t", reference_resolution=24)
    assert [f.name for f in files] == ["tradeoff.md", "tradeoff.json"] and not (tmp_path / "tradeoff.png").exists()
    assert "matplotlib is not installed" in (tmp_path / "tradeoff.md").read_text()


def test_tradeoff_needs_a_sample_as_its_truth(tmp_path, capsys):
    from acquisition.cli import main

    campaign, rig = _demo()
    c = tmp_path / "c.toml"
    c.write_text(campaign.text)
    r = tmp_path / "rig.toml"
    r.write_text(dump_rig(dataclasses.replace(rig, sample=None)))
    out = tmp_path / "out"
    assert main(["tradeoff", str(c), "--rig", str(r), "--resolutions", "3", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "no [sample] table" in err and "--sample" in err and err.count("\n") == 1
    assert not out.exists()  # nothing written
    bad = tmp_path / "bad.toml"
    bad.write_text('[sample]\nmodel = "Lambert"\nalbedo = 0.3\nroughness = 2\n')
    assert main(["tradeoff", str(c), "--rig", str(r), "--sample", str(bad), "--out", str(out)]) == 2
    assert "sample.roughness" in capsys.readouterr().err and not out.exists()
    good = tmp_path / "sample.toml"
    good.write_text("[sample]\n" + "\n".join(f"{k} = {json.dumps(v)}" for k, v in SMOOTH.items()) + "\n")
    assert main(["tradeoff", str(c), "--rig", str(r), "--sample", str(good), "--resolutions", "3",
                 "--symmetry", "declared", "--out", str(out)]) == 0
    assert (out / "tradeoff.json").exists()


def test_rigs_the_fast_path_does_not_cover_are_simulated_through_the_runner(tmp_path):
    from acquisition.planner import make_plan
    from acquisition.study.fast_study import UnsupportedStudy, simulate_plan

    campaign, rig = _demo()
    c = dataclasses.replace(campaign, grid=dataclasses.replace(campaign.grid, resolution=3))
    plan = make_plan(c, rig)

    def refuse(plan, rig=None):
        raise UnsupportedStudy("not covered")

    slow, hardware_s = _simulate(plan, c, rig, tmp_path / "run", refuse, UnsupportedStudy)
    assert (tmp_path / "run" / "journal.sqlite").exists()
    fast, fast_s = _simulate(plan, c, rig, tmp_path / "unused", simulate_plan, UnsupportedStudy)
    assert not (tmp_path / "unused").exists()
    np.testing.assert_array_equal(slow.brdf.f_r, fast.brdf.f_r)
    assert hardware_s == fast_s


# ----------------------------------------------------------------------------- designs compared


@pytest.fixture(scope="module")
def designs():
    campaign, rig = _demo()
    rig = dataclasses.replace(rig, sample=SMOOTH)
    lines = []
    rows = tradeoff_study(campaign, rig, (4,), symmetry="declared", half_diff_steps=(4, 8), max_samples=400,
                          validation=4000, progress=lines.append)
    return campaign, rig, rows, lines


def test_half_diff_designs_give_rows_with_their_label_finite_errors_and_the_plans_hours(designs):
    from acquisition.planner import make_plan
    from acquisition.study.tradeoff import _setting_campaign

    campaign, rig, rows, lines = designs
    assert [(r.design, r.resolution, r.symmetry) for r in rows] == [
        ("uniform", 4, "isotropic+reciprocal"), ("half-diff", 4, "isotropic+reciprocal"),
        ("half-diff", 8, "isotropic+reciprocal")]
    for r in rows[1:]:
        assert r.simulated and r.samples > 0
        assert all(math.isfinite(x) for x in (r.error, r.cell_error, r.reference_error, r.coverage))
        assert 0 < r.error < 1 and r.coverage > 0.9
        c = _setting_campaign(campaign, "half-diff", r.resolution, True, True)
        assert c.design.kind == "half-diff" and c.design.theta_h_steps == c.design.theta_d_steps == c.design.phi_d_steps \
            == r.resolution
        plan = make_plan(c, rig)
        assert r.configurations == len(plan) and r.hours == plan.estimate["total_s"] / 3600.0
    assert rows[2].error < rows[1].error and rows[2].hours > rows[1].hours
    assert any(line.startswith("[2/3] half-diff 4 steps") for line in lines)


def test_uniform_rows_are_unchanged_by_the_half_diff_designs(designs):
    campaign, rig, rows, _ = designs
    alone = tradeoff_study(campaign, rig, (4,), symmetry="declared", max_samples=400, validation=4000)
    assert len(alone) == 1
    a, b = dataclasses.asdict(alone[0]), dataclasses.asdict(rows[0])
    a.pop("wall_s"), b.pop("wall_s")
    assert a == b


def test_tradeoff_files_name_the_design(designs, tmp_path):
    _, _, rows, _ = designs
    write_tradeoff(rows, tmp_path, title="t", reference_resolution=24, validation=4000)
    md = (tmp_path / "tradeoff.md").read_text()
    assert "| design |" in md and "| half-diff | stop-and-go | 8 |" in md and "| uniform | stop-and-go | 4 |" in md
    saved = json.loads((tmp_path / "tradeoff.json").read_text())["rows"]
    assert [r["design"] for r in saved] == ["uniform", "half-diff", "half-diff"]
    assert (tmp_path / "tradeoff.png").stat().st_size > 1000


@pytest.mark.parametrize("text", ["4;6", "4,,6", "x", "1", "65", ""])
def test_bad_half_diff_step_lists_are_value_errors(text):
    with pytest.raises(ValueError, match="--half-diff-steps"):
        parse_half_diff_steps(text)


def test_half_diff_steps_parse_and_odd_steps_are_refused_for_a_reciprocal_campaign():
    assert parse_half_diff_steps("12,4, 8,4") == (4, 8, 12)
    assert parse_half_diff_steps("5") == (5,)
    with pytest.raises(ValueError, match="odd"):
        parse_half_diff_steps("4,5", reciprocal=True)


@pytest.mark.parametrize("steps, says", [("4;6", "comma-separated integers"), ("4,x", "is not an integer"),
                                         ("4,99", "outside"), ("4,7", "odd")])
def test_gonio_tradeoff_half_diff_steps_bad_list_is_one_line_and_exit_2(tmp_path, capsys, steps, says):
    from acquisition.cli import main

    c = tmp_path / "c.toml"
    c.write_text((DEFAULTS / "demo_campaign.toml").read_text())
    r = tmp_path / "rig.toml"
    r.write_text((DEFAULTS / "demo_rig.toml").read_text())
    code = main(["tradeoff", str(c), "--rig", str(r), "--half-diff-steps", steps, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "--half-diff-steps" in lines[0] and says in lines[0]
    assert not (tmp_path / "o").exists()


def test_cmd_tradeoff_with_half_diff_designs_end_to_end(tmp_path, capsys):
    campaign, rig = _demo()
    c = tmp_path / "c.toml"
    c.write_text(campaign.text)
    r = tmp_path / "rig.toml"
    r.write_text(dump_rig(dataclasses.replace(rig, sample=SMOOTH)))
    args = _parser().parse_args(["tradeoff", str(c), "--rig", str(r), "--resolutions", "3", "--symmetry", "declared",
                                 "--half-diff-steps", "4", "--validation-pairs", "2000",
                                 "--out", str(tmp_path / "out")])
    assert cmd_tradeoff(args) == 0
    out, err = capsys.readouterr()
    assert "[2/2] half-diff 4 steps, symmetry isotropic+reciprocal" in err
    assert re.search(r"^\| half-diff \| stop-and-go \| 4 \| isotropic\+reciprocal \|", out, flags=re.M)


@pytest.fixture(scope="module")
def flown():
    """The demo's uniform R = 4 stop-and-go and as a fly scan, and a small adaptive budget."""
    campaign, rig = _demo()
    rows = tradeoff_study(campaign, rig, (4,), symmetry="declared", fly=True, adaptive_budgets_h=(0.08,),
                          validation=4000)
    return {(r.design, r.scan): r for r in rows}


def test_fly_rows_take_less_time_per_sample_and_are_scored_from_their_samples(flown):
    sg, fly = flown["uniform", "stop-and-go"], flown["uniform", "fly"]
    assert fly.simulated and fly.samples > 5 * sg.samples  # a reading every window along each path
    per_fly, per_sg = fly.hours / fly.samples, sg.hours / sg.samples
    assert per_fly < per_sg / 10
    for r in (sg, fly):
        assert 0 < r.scattered_error < 0.1 and 0 < r.error_estimate < 1 and r.scattered_coverage > 0.9


def test_an_adaptive_row_spends_its_budget_and_is_scored_stop_and_go_and_flown(flown):
    for scan in ("stop-and-go", "fly"):
        a = flown["adaptive", scan]
        assert a.simulated and a.budget_h == 0.08 and 0 < a.hours <= 0.08 * (1 + 1e-9)
        assert a.samples <= a.configurations
        assert math.isnan(a.error) and 0 < a.scattered_error < 0.1  # no matrix of its own; the samples' reconstruction
        assert 0 < a.error_estimate < 1
    assert flown["adaptive", "fly"].samples > 5 * flown["adaptive", "stop-and-go"].samples  # sweeps stream


def test_budgets_parse_and_bad_ones_are_value_errors():
    from acquisition.study.tradeoff import parse_budgets

    assert parse_budgets("1, 0.25,0.25") == (0.25, 1.0)
    for bad in ("", "x", "0", "-1", "nan", "1000"):
        with pytest.raises(ValueError, match="--adaptive-budgets"):
            parse_budgets(bad)


def test_a_failed_setting_keeps_the_finished_ones_and_says_why(tmp_path, capsys):
    """A budget below the adaptive pilot cannot be studied: the grid's row is still computed and
    written, the failed setting is a line with its error, and the exit code says so."""
    campaign, rig = _demo()
    c = tmp_path / "c.toml"
    c.write_text(campaign.text)
    r = tmp_path / "rig.toml"
    r.write_text(dump_rig(dataclasses.replace(rig, sample=SMOOTH)))
    out = tmp_path / "out"
    args = _parser().parse_args(["tradeoff", str(c), "--rig", str(r), "--resolutions", "3", "--symmetry", "declared",
                                 "--adaptive-budgets", "0.01", "--validation-pairs", "1000", "--no-scattered",
                                 "--out", str(out)])
    assert cmd_tradeoff(args) == 2  # every failure a setting that cannot be: bad input
    stdout, err = capsys.readouterr()
    failed = "adaptive, budget 0.01 h, symmetry isotropic+reciprocal: failed: "
    assert re.search(r"^\| uniform \| stop-and-go \| 3 \| isotropic\+reciprocal \|", stdout, flags=re.M)
    lines = [line for line in err.splitlines() if line.startswith("gonio tradeoff: ")]
    assert len(lines) == 2 and failed in lines[0] and "design.budget_h: 0.01 h is less than the pilot" in lines[0]
    assert "1 of 2 settings failed" in lines[1]
    doc = json.loads((out / "tradeoff.json").read_text())
    assert [(row["design"], row["resolution"]) for row in doc["rows"]] == [("uniform", 3)]
    assert doc["rows"][0]["error"] is not None and math.isfinite(doc["rows"][0]["error"])
    (entry,) = doc["failed"]
    assert entry["design"] == "adaptive" and entry["budget_h"] == 0.01 and "less than the pilot" in entry["error"]
    md = (out / "tradeoff.md").read_text()
    assert "| uniform | stop-and-go | 3 |" in md
    assert "> failed: adaptive, budget 0.01 h, symmetry isotropic+reciprocal: " in md and "less than the pilot" in md
    assert (out / "tradeoff.png").stat().st_size > 1000  # the figure of the finished row


def test_a_failed_setting_is_a_row_that_says_why_and_the_study_goes_on():
    campaign, rig = _demo()
    rows = tradeoff_study(campaign, dataclasses.replace(rig, sample=SMOOTH), (3,), symmetry="declared",
                          adaptive_budgets_h=(0.01,), validation=1000, scattered=False)
    ok, bad = rows
    assert not ok.failed and ok.simulated and math.isfinite(ok.error)
    assert bad.failed_on_input and "budget_h" in bad.failed and not bad.simulated and bad.design == "adaptive"
    assert tradeoff_table(rows)[0].count("\n| ") == tradeoff_table([ok])[0].count("\n| ")  # the failed one left out
