import numpy as np
import pytest

from drivers.config import ConfigError
from processing.merl import write_merl
from processing.models import CookTorrance
from simulator.sample import sample_from_table


def test_models_from_tables():
    s = sample_from_table({"model": "CookTorrance", "kd": [0.1, 0.2, 0.3], "ks": 0.5, "roughness": 0.2, "ior": 0.2,
                           "ior_imag": 3.0, "fresnel": "conductor", "seed": 4})
    assert s.seed == 4 and s.model.channels == 3 and s.model.fresnel == "conductor"
    assert sample_from_table(None).model.eval(np.array([0, 0, 1.0]), np.array([0, 0, 1.0])) == pytest.approx(0.5 / np.pi)


@pytest.mark.parametrize("table,key", [
    ({"model": "GGX"}, "sample.model"),
    ({"model": "Lambert"}, "sample.albedo"),
    ({"model": "Lambert", "albedo": 0.5, "colour": 1}, "sample.colour"),
    ({"model": "Lambert", "albedo": 2.0}, "sample"),
    ({"model": "Lambert", "albedo": 0.5, "seed": -1}, "sample.seed"),
    ({"model": "MERL"}, "sample.file"),
    ({"model": "MERL", "file": "nothere.binary"}, "sample.file"),
])
def test_bad_sample_tables(table, key):
    with pytest.raises(ConfigError, match=rf"rig.toml: {key}"):
        sample_from_table(table, "rig.toml")


def test_a_merl_file_as_the_sample(tmp_path):
    truth = CookTorrance([0.1, 0.2, 0.3], 0.5, 0.3, 1.5)
    write_merl(tmp_path / "ct.binary", truth)
    s = sample_from_table({"model": "MERL", "file": "ct.binary", "seed": 2}, str(tmp_path / "rig.toml"))
    wi = np.array([np.sin(0.5), 0.0, np.cos(0.5)])
    wo = np.array([-np.sin(0.6), 0.0, np.cos(0.6)])
    assert np.allclose(s.model.eval(wi, wo), truth.eval(wi, wo), rtol=0.05)


def test_a_merl_sample_read_between_its_bins(tmp_path):
    """interpolation = "linear": the file as a continuous material — nearer its smooth source
    than MERL's nearest-bin steps; "nearest" (the default) is MERL's own lookup."""
    from processing.isotropic import IsotropicTable
    from processing.merl import MERLBRDF

    truth = CookTorrance(0.1, 0.5, 0.3, 1.5)
    write_merl(tmp_path / "ct.binary", truth)
    rig = str(tmp_path / "rig.toml")
    near = sample_from_table({"model": "MERL", "file": "ct.binary"}, rig).model
    lin = sample_from_table({"model": "MERL", "file": "ct.binary", "interpolation": "linear"}, rig)
    assert isinstance(near, MERLBRDF) and isinstance(lin.model, IsotropicTable) and "linear" in lin.description
    rng = np.random.default_rng(3)
    t = rng.uniform(0.05, 1.3, (2, 4000))
    p = rng.uniform(-np.pi, np.pi, (2, 4000))
    wi = np.stack([np.sin(t[0]) * np.cos(p[0]), np.sin(t[0]) * np.sin(p[0]), np.cos(t[0])], axis=-1)
    wo = np.stack([np.sin(t[1]) * np.cos(p[1]), np.sin(t[1]) * np.sin(p[1]), np.cos(t[1])], axis=-1)
    f = truth.eval(wi, wo)
    err = {name: np.linalg.norm(m.eval(wi, wo).mean(axis=-1) - f) / np.linalg.norm(f)
           for name, m in (("nearest", near), ("linear", lin.model))}
    assert np.all(np.isfinite(list(err.values())))
    assert err["linear"] < 0.5 * err["nearest"]
    with pytest.raises(ConfigError, match=r"rig.toml: sample.interpolation"):
        sample_from_table({"model": "MERL", "file": "ct.binary", "interpolation": "cubic"}, rig)
