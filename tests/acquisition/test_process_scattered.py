"""gonio process --reconstruction scattered: the matrix (and the MERL table) from the BRDF
reconstructed from the samples, the reconstruction's own error estimate in the summary."""

import json
import tomllib
from importlib import resources

import numpy as np
import pytest

from acquisition.campaign import parse_campaign
from acquisition.cli import main
from acquisition.methods import METHODS
from acquisition.products.process import ProcessSettings, process_folder
from acquisition.run.staged import run_campaign
from drivers.rig import parse_rig
from processing.matrix import CellState, brdf_matrix
from simulator.sample import sample_from_table

DEFAULTS = resources.files("acquisition") / "defaults"


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """The demo campaign at R = 6 (108 configurations), simulated."""
    rig = parse_rig(tomllib.loads((DEFAULTS / "demo_rig.toml").read_text()), "demo_rig.toml")
    text = (DEFAULTS / "demo_campaign.toml").read_text().replace("resolution = 8", "resolution = 6")
    folder = tmp_path_factory.mktemp("demo") / "run"
    run_campaign(parse_campaign(tomllib.loads(text), "demo_campaign.toml", text), rig, folder, simulate=True)
    return folder, sample_from_table(rig.sample, rig.path).model


def test_the_matrix_from_the_reconstruction_is_near_the_truth_and_binning_wins_on_a_grid(demo, tmp_path):
    folder, truth = demo
    errors = {}
    for how in ("binned", "scattered"):
        summary = process_folder(folder, ProcessSettings(terms=2, reconstruction=how, resolution=6,
                                                         parametrization="standard"))
        assert summary["reconstruction"]["method"] == how
        m = np.load(folder / "products" / "matrix.npz")
        values, state = m["values"], m["state"]
        t = brdf_matrix(truth, 6, max_zenith_deg=80.0)
        ok = np.isin(state, (CellState.MEASURED, CellState.SYMMETRY)) & np.isfinite(values)
        assert ok.mean() > 0.9
        errors[how] = np.linalg.norm(values[ok] - t[ok]) / np.linalg.norm(t[ok])
    r = summary["reconstruction"]
    assert r["error_estimate"] is not None and 0 < r["error_estimate"] < 1 and r["neighbours"] >= 1
    # a grid design measures at the cell centres: binning is the measurement itself there,
    # which is why "auto" bins grid designs and reconstructs only samples that sit on no grid
    assert errors["scattered"] < 0.02, errors
    assert errors["binned"] < errors["scattered"], errors


def test_the_cli_says_how_and_writes_a_merl_table_from_the_reconstruction(demo, capsys):
    folder, _ = demo
    assert main(["process", str(folder), "--reconstruction", "scattered", "--terms", "2", "--merl", "8,8,8"]) == 0
    out = capsys.readouterr().out
    assert "from the scattered samples" in out and "leave-one-out error estimate" in out
    summary = json.loads((folder / "products" / "manifest.json").read_text())["summary"]
    assert summary["merl"]["file"] == "brdf.binary" and (folder / "products" / "brdf.binary").exists()
    assert "matrix from the scattered samples" in (folder / "products" / "report.md").read_text()


def test_a_bad_reconstruction_is_one_line_and_exit_2(demo, capsys):
    folder, _ = demo
    assert main(["process", str(folder), "--reconstruction", "cubic"]) == 2
    assert "--reconstruction" in capsys.readouterr().err
    with pytest.raises(ValueError, match="--reconstruction 'cubic'"):
        ProcessSettings(reconstruction="cubic")


@pytest.mark.parametrize("design,scan,expected", [
    ("uniform", "stop-and-go", "binned"), ("half-diff", "stop-and-go", "binned"), ("adaptive", "stop-and-go", "scattered"),
    ("uniform", "fly", "scattered"), ("half-diff", "fly", "scattered"), ("adaptive", "fly", "scattered"),
])
def test_the_default_reconstruction_follows_the_design(design, scan, expected):
    assert METHODS[(design, scan)].reconstruction == expected
