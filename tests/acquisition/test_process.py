"""End to end: a simulated photocell campaign of a Cook–Torrance sample, processed."""

import json
import tomllib
from importlib import resources

import numpy as np
import pytest

from acquisition.products.process import ProcessSettings, process_folder
from drivers.rig import parse_rig
from processing.matrix import CellState, brdf_matrix
from simulator.sample import sample_from_table

from ..folders import copy_of, simulated_demo_folder

DEFAULTS = resources.files("acquisition") / "defaults"


@pytest.fixture(scope="module")
def processed(tmp_path_factory):
    rig = parse_rig(tomllib.loads((DEFAULTS / "demo_rig.toml").read_text()), "demo_rig.toml")
    folder = copy_of(simulated_demo_folder(tmp_path_factory), tmp_path_factory.mktemp("ct") / "run")
    summary = process_folder(folder, ProcessSettings(terms=4))
    return rig, folder, summary


def test_matrix_reproduces_the_analytic_truth_within_the_noise(processed):
    rig, folder, _ = processed
    with np.load(folder / "products" / "matrix.npz") as npz:
        data = dict(npz)
    truth = brdf_matrix(sample_from_table(rig.sample).model, int(data["resolution"]), max_zenith_deg=float(data["max_zenith_deg"]))
    measured = data["state"] == CellState.MEASURED
    values, var = data["values"][measured], data["variance"][measured]
    z = (values - truth[measured]) / np.sqrt(var)
    # within the noise: the aperture average differs from the cell-centre point value by far
    # less than the noise except on the steepest part of the lobe
    assert np.median(np.abs(z)) < 2.0
    assert np.linalg.norm(values - truth[measured]) / np.linalg.norm(truth[measured]) < 2e-3


def test_fitted_parameters_recover_the_truth(processed):
    _, folder, summary = processed
    fit = json.loads((folder / "products" / "fits.json").read_text())["CookTorrance"]
    truth = {"kd": 0.25, "ks": 0.6, "roughness": 0.25, "ior": 1.5}
    tolerance = {"kd": 0.005, "ks": 0.03, "roughness": 0.01, "ior": 0.03}
    for name, value in truth.items():
        assert abs(fit["params"][name] - value) < tolerance[name], (name, fit["params"][name])
        # and the stated uncertainties are of the right size (within 5 sigma)
        assert abs(fit["params"][name] - value) < 5 * fit["uncertainties"][name] + 1e-3


def test_processing_again_reuses_the_products(processed):
    _, folder, summary = processed
    stamp = (folder / "products" / "matrix.npz").stat().st_mtime_ns
    again = process_folder(folder, ProcessSettings(terms=4))
    assert again == summary and (folder / "products" / "matrix.npz").stat().st_mtime_ns == stamp
    other = process_folder(folder, ProcessSettings(terms=2))  # other settings: recomputed
    assert other["factorization"]["terms"] == 2


def test_a_matrix_beyond_the_memory_limit_factorizes_out_of_core(processed):
    pytest.importorskip("dask.array")
    _, folder, summary = processed
    # the demo matrix has missing cells (occlusion), which only the in-memory completion can fill
    small = process_folder(folder, ProcessSettings(terms=4, memory_limit_bytes=1))
    assert small["factorization"]["method"] == "als"
    # a fully filled one goes out of core
    from acquisition.products.process import _factorize
    from processing.matrix import BRDFMatrix

    with np.load(folder / "products" / "matrix.npz") as data:
        filled = np.where(np.isnan(data["values"]), 0.1, data["values"])
        m = BRDFMatrix(int(data["resolution"]), float(data["max_zenith_deg"]), filled, data["count"], data["variance"],
                       np.full(filled.shape, CellState.MEASURED, dtype=data["state"].dtype))
    choice = _factorize({"standard": m}, ProcessSettings(terms=4, memory_limit_bytes=1))
    fac = choice.factorization
    assert fac.method == "randomized-dask" and "out of core" in choice.why
    from processing.factorize import factorize

    # a bar on a fixed-pass randomized SVD (no stopping rule): measured at the optimum to 1e-15
    # on every CPU configuration (issue 20)
    assert fac.relative_error <= factorize(filled, 4).relative_error * 1.01


def test_the_white_calibration_in_force_at_run_time_is_applied_by_default(tmp_path, monkeypatch, capsys):
    """A photocell run under a white calibration (a standard certified at 0.90, not the
    campaign's 0.99): ``gonio process`` applies it without being told, from the run folder's copy."""
    from acquisition.cli import main
    from calibration.files import write_calibration

    from .test_manual import SIM_RIG

    monkeypatch.chdir(tmp_path)
    (tmp_path / "rig.toml").write_text(SIM_RIG.read_text() + '\n[sample]\nmodel = "Lambert"\nalbedo = 0.5\nseed = 2\n')
    (tmp_path / "c.toml").write_text('[campaign]\nname = "w"\n[grid]\nresolution = 2\nmax_zenith_deg = 60.0\n'
                                     '[symmetry]\nisotropic = true\nreciprocal = true\n[reference]\nwhite_every_s = 30\n')
    cal = write_calibration("white", {"name": "test standard", "reflectance": 0.90}, tmp_path / "lab")
    folder = tmp_path / "f"
    assert main(["run", "c.toml", "--rig", "rig.toml", "--out", str(folder), "--simulate", "--calibration", str(cal.path)]) == 0
    cal.path.unlink()  # gone from where it was: the run folder's copy is found by id

    def values(*extra):
        assert main(["process", str(folder), "--terms", "1", *extra]) == 0, capsys.readouterr().err
        capsys.readouterr()
        with np.load(folder / "products" / "matrix.npz") as data:
            return data["values"][data["state"] == CellState.MEASURED]

    applied, plain = values(), values("--no-run-calibrations")
    assert applied.size > 0
    np.testing.assert_allclose(applied, plain * 0.90 / 0.99, rtol=1e-9)
