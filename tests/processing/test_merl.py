"""MERL .binary: layout, nearest-bin lookup, round trip, corrupt files, use as a simulated sample."""

import os

import numpy as np
import pytest

from processing.geometry import half_diff_to_directions, spherical_to_vector
from processing.merl import (
    MERL_FILE_SIZE,
    MERL_SCALE,
    MERL_SHAPE,
    MERLBRDF,
    MERLFormatError,
    merl_index,
    read_merl,
    tabulate,
    write_merl,
)
from processing.models import CookTorrance, Lambert

MODEL = CookTorrance([0.1, 0.2, 0.3], [0.5, 0.6, 0.7], 0.3, 1.5)


@pytest.fixture(scope="module")
def merl_file(tmp_path_factory):
    return write_merl(tmp_path_factory.mktemp("merl") / "ct.binary", MODEL)


@pytest.fixture(scope="module")
def merl(merl_file):
    return read_merl(merl_file)


def random_pairs(n, seed=0, max_zenith_deg=90.0):
    rng = np.random.default_rng(seed)
    c = np.cos(np.radians(max_zenith_deg))
    def one():
        return spherical_to_vector(np.arccos(rng.uniform(c, 1, n)), rng.uniform(0, 2 * np.pi, n))
    return one(), one()


def bin_centre_of(index):
    """Directions at the centre of flat bins, from the layout in docs/hardware.md (written out
    independently of the module)."""
    ih, rest = np.divmod(index, 180 * 90)
    idd, ipd = np.divmod(rest, 180)
    return half_diff_to_directions(((ih + 0.5) / 90) ** 2 * np.pi / 2, 0.3, (idd + 0.5) / 90 * np.pi / 2, (ipd + 0.5) / 180 * np.pi)


def test_file_layout_size_header_and_scale(merl_file):
    assert os.path.getsize(merl_file) == MERL_FILE_SIZE == 34_992_012
    raw = merl_file.read_bytes()
    np.testing.assert_array_equal(np.frombuffer(raw[:12], "<i4"), [90, 90, 180])
    planes = np.frombuffer(raw[12:], "<f8").reshape(3, -1)
    # near the mirror configuration (θh = 1e-4 rad: bin 0; exactly 0 leaves φh, hence φd,
    # undefined), θd = 30.25°, φd = 0.25°: index 180·int(30.25/90·90) = 180·30
    wi, wo = half_diff_to_directions(1e-4, 0.7, np.radians(30.25), np.radians(0.25))
    k = 180 * 30
    assert merl_index(wi, wo) == k
    np.testing.assert_allclose(planes[:, k] * [1 / 1500, 1.15 / 1500, 1.66 / 1500], MODEL.eval(*bin_centre_of(k)), rtol=1e-12)
    # bins whose centre lies below the horizon hold the database's marker −1
    assert np.any(planes == -1.0) and not np.any((planes < 0) & (planes != -1.0))


def test_index_follows_the_nonlinear_theta_h_mapping():
    # θh just inside bin i: θh = ((i + 0.01)/90)² · π/2; θd, φd fixed in bin (10, 20)
    i = np.array([0, 1, 2, 10, 45, 89])
    wi, wo = half_diff_to_directions(((i + 0.01) / 90) ** 2 * np.pi / 2, 1.0, np.radians(10.5), np.radians(20.5))
    np.testing.assert_array_equal(merl_index(wi, wo), 20 + 180 * 10 + 180 * 90 * i)


def test_phi_d_is_folded_by_reciprocity():
    # swapping ωi and ωo turns φd into φd ± π: the same bin
    wi, wo = random_pairs(2000, seed=4)
    np.testing.assert_array_equal(merl_index(wi, wo), merl_index(wo, wi))


def test_lookup_is_the_nearest_bin_value(merl):
    """At random directions the table returns the model's value at the centre of their bin."""
    wi, wo = random_pairs(5000, seed=1)
    f = merl.eval(wi, wo)
    valid = ~np.isnan(f).any(axis=-1)
    centre = MODEL.eval(*bin_centre_of(merl_index(wi[valid], wo[valid])))
    np.testing.assert_allclose(f[valid], centre, rtol=1e-12)


def test_round_trip_matches_the_model_within_binning_error(merl):
    wi, wo = random_pairs(20000, seed=2)
    f, ref = merl.eval(wi, wo), MODEL.eval(wi, wo)
    assert f.shape == (20000, 3) and merl.channels == 3
    nan = np.isnan(f).any(axis=-1)
    assert nan.mean() < 0.02  # invalid bins only straddle the horizon ...
    assert np.all(np.maximum(np.arccos(wi[nan, 2]), np.arccos(wo[nan, 2])) > np.radians(85))  # ... and only there
    inner = (wi[:, 2] > np.cos(np.radians(70))) & (wo[:, 2] > np.cos(np.radians(70)))
    rel = np.abs(f[inner] - ref[inner]) / ref[inner]
    assert np.median(rel) < 1e-3 and rel.max() < 0.1  # 1° bins against a smooth lobe, 1/cos growth at 70°


def test_base_class_conventions_hold(merl):
    below = np.array([0.0, 0.6, -0.8])
    up = np.array([0.0, 0.0, 1.0])
    np.testing.assert_array_equal(merl.eval(below, up), 0.0)
    assert np.all(np.isnan(merl.eval(np.full(3, np.nan), up)))
    with pytest.raises(ValueError, match="unit length"):
        merl.eval(2 * up, up)


def test_invalid_bins_are_nan_or_zero_as_chosen(merl_file, merl):
    # grazing pairs above the horizon whose bin centre lies below it
    wi, wo = random_pairs(20000, seed=5)
    invalid = merl.table[0].ravel()[merl_index(wi, wo)] < 0
    assert invalid.sum() > 10
    np.testing.assert_array_equal(np.isnan(merl.eval(wi, wo)), np.broadcast_to(invalid[:, None], (20000, 3)))
    zero = read_merl(merl_file, invalid="zero").eval(wi, wo)
    np.testing.assert_array_equal(zero[invalid], 0.0)
    np.testing.assert_array_equal(zero[~invalid], merl.eval(wi[~invalid], wo[~invalid]))


def test_write_a_merl_brdf_and_a_table(tmp_path, merl):
    again = read_merl(write_merl(tmp_path / "copy.binary", merl))
    np.testing.assert_allclose(again.table, merl.table, rtol=1e-15)
    table = tabulate(Lambert(0.5))
    assert table.shape == (3,) + MERL_SHAPE
    grey = read_merl(write_merl(tmp_path / "grey.binary", table))
    wi, wo = random_pairs(100, seed=3, max_zenith_deg=80)
    np.testing.assert_allclose(grey.eval(wi, wo), 0.5 / np.pi, rtol=1e-14)


def test_write_is_atomic_and_refuses_to_overwrite(tmp_path, merl):
    path = write_merl(tmp_path / "a.binary", merl)
    with pytest.raises(FileExistsError, match="a.binary"):
        write_merl(path, merl)
    write_merl(path, merl, overwrite=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.binary"]  # no temporary left behind


def test_write_rejects_bad_tables_and_models(tmp_path):
    with pytest.raises(ValueError, match="shape"):
        write_merl(tmp_path / "x.binary", np.zeros((3, 90, 90)))
    with pytest.raises(ValueError, match="3 channels"):
        write_merl(tmp_path / "x.binary", Lambert([0.1, 0.2]))
    bad = np.zeros((3,) + MERL_SHAPE)
    bad[0, 0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        write_merl(tmp_path / "x.binary", bad)
    assert not list(tmp_path.iterdir())


def test_truncated_file_is_a_clear_error(tmp_path, merl_file):
    path = tmp_path / "short.binary"
    path.write_bytes(merl_file.read_bytes()[:-8])
    with pytest.raises(MERLFormatError, match=r"short\.binary.*expected 34992012 bytes.*has 34992004"):
        read_merl(path)


def test_wrong_dims_are_a_clear_error(tmp_path, merl_file):
    data = bytearray(merl_file.read_bytes())
    data[:12] = np.array([180, 90, 90], "<i4").tobytes()
    path = tmp_path / "dims.binary"
    path.write_bytes(bytes(data))
    with pytest.raises(MERLFormatError, match=r"dims\.binary.*expected dims \(90, 90, 180\).*\(180, 90, 90\)"):
        read_merl(path)


def test_non_finite_content_is_a_clear_error(tmp_path, merl_file):
    data = bytearray(merl_file.read_bytes())
    data[12 + 8 * 1000:12 + 8 * 1001] = np.array([np.inf]).tobytes()
    path = tmp_path / "inf.binary"
    path.write_bytes(bytes(data))
    with pytest.raises(MERLFormatError, match=r"inf\.binary.*1 non-finite"):
        read_merl(path)


def test_missing_file_names_it(tmp_path):
    with pytest.raises(FileNotFoundError, match="nothing.binary"):
        read_merl(tmp_path / "nothing.binary")


def test_scale_factors_are_the_databases():
    np.testing.assert_allclose(MERL_SCALE, [1 / 1500, 1.15 / 1500, 1.66 / 1500], rtol=0)


def test_merl_brdf_rejects_bad_tables():
    with pytest.raises(ValueError, match="shape"):
        MERLBRDF(np.zeros((3, 10, 10, 10)))
    with pytest.raises(ValueError, match="invalid must be one of"):
        MERLBRDF(np.zeros((3,) + MERL_SHAPE), invalid="skip")


def test_the_simulated_photocell_reads_a_merl_sample_like_its_model(merl_file):
    """A MERLBRDF is a drop-in sample for the simulator (read with invalid='zero')."""
    from drivers.kinematics import Geometry
    from simulator.photocell import PhotocellModel, photocurrent_a

    sample = read_merl(merl_file, invalid="zero")
    geometry, cell = Geometry(), PhotocellModel()
    phi_i, theta_i = np.array([0.0, 30.0, 90.0]), np.array([20.0, 45.0, 60.0])
    phi_o, theta_o = np.array([180.0, 200.0, 300.0]), np.array([20.0, 40.0, 30.0])
    measured = photocurrent_a(sample, geometry, cell, phi_i, theta_i, phi_o, theta_o, 1.0)
    modelled = photocurrent_a(MODEL, geometry, cell, phi_i, theta_i, phi_o, theta_o, 1.0)
    np.testing.assert_allclose(measured, modelled, rtol=0.02)
