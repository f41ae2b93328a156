"""acquisition.products.judgement: the groups held out together, the truth of a simulated run, the
holes filled from the prior, and a process run's products judged as their readers see them."""

import json
import tomllib
from importlib import resources

import numpy as np
import pytest

from acquisition.campaign import parse_campaign
from acquisition.products.judgement import MERL_NATIVE, FilledFromPrior, describe_error, filled_from_prior, sample_groups, simulated_truth
from acquisition.products.process import ProcessSettings, process_folder
from acquisition.reduction.reduce import load_samples
from acquisition.run.journal import Journal
from acquisition.run.staged import run_campaign
from drivers.rig import load_rig
from processing.matrix import CellState
from processing.models import CookTorrance
from processing.product_error import validation_pairs
from processing.scattered import ScatteredBRDF

from ..folders import built_once, copy_of

DEFAULTS = resources.files("acquisition") / "defaults"
# the demo's adaptive campaign on a smaller budget: a pilot and a few stages
ADAPTIVE = (DEFAULTS / "demo_adaptive.toml").read_text().replace("budget_h = 0.25", "budget_h = 0.06")
assert "budget_h = 0.06" in ADAPTIVE


@pytest.fixture(scope="module")
def adaptive_folder(tmp_path_factory):
    def build(path):
        rig = load_rig(DEFAULTS / "demo_rig.toml")
        run_campaign(parse_campaign(tomllib.loads(ADAPTIVE), "adaptive.toml", ADAPTIVE), rig, path, simulate=True)

    return built_once(tmp_path_factory, "products-demo-adaptive-0.06h", build)


def _meta(folder):
    with Journal.open(folder, read_only=True) as j:
        return j.meta()


def test_configurations_are_held_out_in_five_folds_that_cut_across_the_stages(adaptive_folder):
    from acquisition.designs.adaptive_stages import ADAPTIVE_STAGES
    from acquisition.products.judgement import FOLDS
    from acquisition.run.staged import read_stages

    meta = _meta(adaptive_folder)
    s = load_samples(adaptive_folder)
    ok = s.brdf.valid
    groups = sample_groups(s, ok, None)
    counts = np.bincount(groups)
    assert len(counts) == FOLDS and counts.max() - counts.min() <= 1  # balanced
    np.testing.assert_array_equal(groups, sample_groups(s, ok, None))  # seeded
    stage_of = np.concatenate([np.full(len(st), st.number) for st in read_stages(meta, ADAPTIVE_STAGES)])
    assert len(stage_of) == groups.size
    for number in set(stage_of.tolist()):  # a stage is no fold: every one of some size feeds every fold
        if np.sum(stage_of == number) >= 5 * FOLDS:
            assert set(groups[stage_of == number].tolist()) == set(range(FOLDS)), number
    assert max(np.sum(stage_of == n) for n in set(stage_of.tolist())) >= 5 * FOLDS
    # a fly scan: its paths whole
    from acquisition.designs.adaptive_fly_model import path_ids
    from acquisition.methods import SCAN_MODES

    fly = sample_groups(s, ok, SCAN_MODES["fly"].groups(s))
    np.testing.assert_array_equal(fly, path_ids(s)[ok])


def test_the_truth_is_known_only_for_a_simulated_run(adaptive_folder):
    meta = _meta(adaptive_folder)
    truth = simulated_truth(meta)
    assert isinstance(truth, CookTorrance) and "roughness=0.25" in repr(truth)
    assert simulated_truth({**meta, "simulated": "False"}) is None


def test_holes_take_the_prior_and_are_counted_as_measured_without_samples():
    wi, wo = validation_pairs(80.0, 300, seed=2)
    keep = (wi[:, 2] > 0.5) & (wo[:, 2] > 0.5)  # nothing beyond 60°: the grazing cells are holes
    model = CookTorrance(0.3, 0.5, 0.3, 1.5)
    from processing.geometry import vector_to_spherical

    (ti, pi), (to, po) = vector_to_spherical(wi[keep]), vector_to_spherical(wo[keep])
    rec = ScatteredBRDF.from_samples(*(np.degrees(a) for a in (pi, ti, po, to)), model.eval(wi[keep], wo[keep]),
                                     isotropic=True, reciprocal=True, max_zenith_deg=80.0, prior=model)
    m = rec.to_matrix(6, parametrization="half-diff")
    holes = m.state == CellState.MISSING
    assert holes.any()
    filled = filled_from_prior(rec, m)
    assert not np.any(filled.state == CellState.MISSING) and np.all(np.isfinite(filled.values))
    assert np.all(filled.count[holes] == 0) and np.all(filled.state[holes] == CellState.MEASURED)
    np.testing.assert_array_equal(filled.values[~holes], m.values[~holes])
    from processing.geometry import spherical_to_vector

    phi = np.linspace(0.0, 2 * np.pi, 24, endpoint=False)
    gi, go = spherical_to_vector(np.radians(85.0), phi), spherical_to_vector(np.radians(30.0), phi[::-1])  # beyond 80°
    qi, qo = np.concatenate([wi[keep][:10], gi]), np.concatenate([wo[keep][:10], go])  # data, and grazing holes
    f, raw = FilledFromPrior(rec).eval(qi, qo), rec.eval(qi, qo)
    assert np.isnan(raw).any() and not np.isnan(raw[:10]).any() and np.all(np.isfinite(f))
    np.testing.assert_array_equal(f[:10], raw[:10])
    np.testing.assert_allclose(f[np.isnan(raw)], model.eval(qi, qo)[np.isnan(raw)], rtol=1e-12)


def test_an_unknown_error_is_said_so():
    assert describe_error({"held_out": None, "note": "no held-out residual"}) == "unknown (no held-out residual)"
    text = describe_error({"held_out": 0.0123, "floor": 0.01, "floor_source": "truth tabulated", "truth": 0.011,
                           "coverage": 0.9, "truth_all": 0.2})
    assert text.startswith("1.23%") and "format floor 1.00%" in text and "judged over 90.00%" in text


def test_process_states_each_product_as_its_reader_reads_it(adaptive_folder, tmp_path):
    folder = copy_of(adaptive_folder, tmp_path / "run")
    summary = process_folder(folder, ProcessSettings(merl_shape=MERL_NATIVE))
    products = summary["products"]
    assert {"reconstruction", "textures.exr", "brdf.binary", "brdf.bsdf", "matrix.npz",
            "fits.json CookTorrance"} <= set(products)
    for name, e in products.items():
        # simulated: the truth is known, and the stated error is within the factor 1.5 of it
        assert e["truth"] is not None and e["held_out"] is not None, (name, e)
        assert e["truth"] / 1.5 <= e["held_out"] <= 1.5 * e["truth"], (name, e)
    assert products["textures.exr"]["floor_source"] == "truth tabulated"
    # the file a renderer reads is the one judged: the textures read back bilinearly
    from processing.product_error import weighted_relative_error
    from processing.textures import TextureBRDF

    wi, wo = validation_pairs(80.0)
    truth = simulated_truth(_meta(folder))
    got = np.nan_to_num(TextureBRDF.from_files(folder / "products" / "textures.exr", "bilinear").eval(wi, wo))
    true_all = weighted_relative_error(got, truth.eval(wi, wo), wi[:, 2] ** 2)[0]
    assert true_all == pytest.approx(products["textures.exr"]["truth_all"], rel=1e-9)
    assert summary["textures"]["resolution"] in (16, 24, 32, 48, 64)
    manifest = json.loads((folder / "products" / "manifest.json").read_text())
    assert "brdf.bsdf" in manifest["files"] and "figures/preview.png" in manifest["files"]
    report = (folder / "products" / "report.md").read_text()
    assert report.splitlines()[2].startswith("- product errors at 20,000 random direction pairs")
