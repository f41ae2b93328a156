"""gonio process chooses the representation: on the demo's glossy sample the half-diff
parametrization, written into textures a renderer can evaluate from the files alone."""

import json
from importlib import resources

import numpy as np
import pytest

from acquisition.cli import main
from acquisition.products.process import ProcessSettings, process_folder
from acquisition.reduction.reduce import load_samples
from drivers.kinematics import directions
from processing.representation import SAME_ERROR_RTOL

from ..folders import copy_of, simulated_demo_folder

DEFAULTS = resources.files("acquisition") / "defaults"


@pytest.fixture
def folder(tmp_path_factory, tmp_path):
    return copy_of(simulated_demo_folder(tmp_path_factory), tmp_path / "run")


def test_the_glossy_demo_is_factorized_in_half_diff_and_the_textures_say_so(folder, capsys):
    assert main(["process", str(folder), "--terms", "4"]) == 0
    out = capsys.readouterr().out
    assert "half-diff" in out and "why:" in out and "held-out error" in out and "textures.exr" in out
    products = folder / "products"
    summary = json.loads((products / "manifest.json").read_text())["summary"]
    f = summary["factorization"]
    assert f["parametrization"] == "half-diff" and f["terms"] == 4
    assert f["relative_error"] <= 0.05  # the bar on the demo
    standard = min(c["sample_error"] for c in f["candidates"] if c["parametrization"] == "standard")
    assert standard > 10 * f["sample_error"], f["candidates"]
    # the choice ranks by the textures' held-out error (as a renderer reads them), the one stated
    held = [c["product_error"] for c in f["candidates"] if c["product_error"] is not None]
    assert f["product_error"] <= min(held) * (1 + SAME_ERROR_RTOL) and summary["products"]["textures.exr"]["held_out"] is not None
    assert (products / "matrix.npz").exists() and (products / "matrix-half-diff.npz").exists()
    # a renderer reading textures.exr alone gets the measured BRDF back at the samples
    pytest.importorskip("OpenEXR")
    from processing.textures import TextureBRDF

    brdf = TextureBRDF.from_files(products / "textures.exr")
    assert brdf.parametrization.name == "half-diff"
    s = load_samples(folder)
    ok = s.brdf.valid
    got = brdf.eval(directions(s.phi_i[ok], s.theta_i[ok]), directions(s.phi_o[ok], s.theta_o[ok]))
    err = np.linalg.norm(got - s.brdf.f_r[ok]) / np.linalg.norm(s.brdf.f_r[ok])
    # the summary's figure is the error of this very file, read as a renderer reads it: the
    # same float32 textures and the same cell lookup, so only a sum's order may differ
    assert err == pytest.approx(f["sample_error"], rel=1e-12)
    md = (products / "report.md").read_text()
    assert "factorization in use: half-diff" in md and "homomorphic p·q·p" in md


def test_a_named_parametrization_and_domain_are_used(folder):
    s = process_folder(folder, ProcessSettings(terms=2, parametrization="standard", domain="log"))
    f = s["factorization"]
    assert (f["parametrization"], f["domain"]) == ("standard", "log")
    assert {(c["parametrization"], c["domain"]) for c in f["candidates"]} == {("standard", "log")}
    with pytest.raises(ValueError, match="--parametrization 'polar'"):
        ProcessSettings(parametrization="polar")


def test_a_target_error_picks_the_fewest_terms(folder):
    s = process_folder(folder, ProcessSettings(terms=None, target_error=0.05))
    f = s["factorization"]
    # binned: the target is the factorization's own error against its matrix (J's to fix)
    assert f["relative_error"] <= 0.05 and "fewest terms" in f["why"]


def test_a_merl_file_from_the_measurements(folder, capsys):
    from processing.merl import MERL_FILE_SIZE, read_merl

    assert main(["process", str(folder), "--merl", "8,8,8"]) == 0
    path = folder / "products" / "brdf.binary"
    assert path.stat().st_size == MERL_FILE_SIZE
    table = read_merl(path).table
    assert (table < 0).any() and (table > 0).any()  # no-data bins marked, measured ones kept
    assert main(["process", str(folder), "--merl", "8,8"]) == 2
    assert "three bin counts" in capsys.readouterr().err
