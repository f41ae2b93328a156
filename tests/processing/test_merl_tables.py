"""write_merl from measurements: an IsotropicTable of any resolution resampled to MERL's bins,
no-data bins as the database's −1 marker, round trip through read_merl."""

import os

import numpy as np
import pytest

from processing.geometry import spherical_to_vector
from processing.isotropic import IsotropicTable
from processing.merl import MERL_FILE_SIZE, MERL_SCALE, MERL_SHAPE, bin_centre_directions, read_merl, write_merl
from processing.models import CookTorrance

CT = CookTorrance(0.25, 0.6, 0.25, 1.5, geometry="smith")
EPS = np.finfo(np.float64).eps
#: f_r → stored = f_r / scale → read = stored · scale: two float64 roundings of at most
#: eps/2 each, so the round trip is within eps (relative); asked within 2 eps.
RTOL = 2 * EPS


def samples(n, seed):
    rng = np.random.default_rng(seed)
    ti, to = np.degrees(np.arccos(rng.uniform(0, 1, n))), np.degrees(np.arccos(rng.uniform(0, 1, n)))
    pi, po = rng.uniform(0, 360, n), rng.uniform(0, 360, n)
    wi = spherical_to_vector(np.radians(ti), np.radians(pi))
    wo = spherical_to_vector(np.radians(to), np.radians(po))
    return (pi, ti, po, to), CT.eval(wi, wo)


@pytest.fixture(scope="module")
def centres():
    wi, wo = bin_centre_directions()
    wi, wo = wi.reshape(-1, 3), wo.reshape(-1, 3)
    valid = (wi[:, 2] > 0) & (wo[:, 2] > 0)
    subset = np.random.default_rng(0).choice(wi.shape[0], 40_000, replace=False)
    return wi, wo, valid, subset


def planes_of(path):
    return np.frombuffer(path.read_bytes()[12:], "<f8").reshape(3, -1)


def test_a_sparse_measured_table_round_trips_with_markers_where_it_has_no_data(tmp_path, centres):
    wi, wo, valid, subset = centres
    angles, f = samples(3000, seed=1)
    table = IsotropicTable.from_samples(*angles, f, shape=(16, 16, 16))
    path = write_merl(tmp_path / "sparse.binary", table)
    assert os.path.getsize(path) == MERL_FILE_SIZE
    planes = planes_of(path)
    missing = planes == -1.0
    assert not np.any((planes < 0) & ~missing)  # no other negative value
    np.testing.assert_array_equal(missing[0], missing[1])  # grey: one marker for all channels
    np.testing.assert_array_equal(missing[0], missing[2])
    assert np.all(missing[0][~valid])  # centres below the horizon
    assert missing[0][valid].sum() > 1000  # and bins the table has no data near
    # at MERL's bin centres: −1 exactly where the table's eval is NaN, else its value
    expect = table.eval(wi[subset], wo[subset])
    v = valid[subset]
    np.testing.assert_array_equal(missing[0][subset][v], np.isnan(expect[v]))
    back = read_merl(path)
    got = back.eval(wi[subset], wo[subset])
    assert got.shape == (subset.size, 3)
    for c in range(3):  # the grey table is replicated to R, G, B, each through its own scale
        np.testing.assert_allclose(got[v, c], expect[v], rtol=RTOL)  # NaN (no data) where −1
        has = v & ~np.isnan(expect)
        np.testing.assert_allclose(planes[c][subset][has] * MERL_SCALE[c], expect[has], rtol=RTOL)


def test_a_dense_rgb_table_round_trips(tmp_path, centres):
    wi, wo, valid, subset = centres
    rgb = CookTorrance([0.1, 0.2, 0.3], [0.5, 0.6, 0.7], 0.3, 1.5)
    table = IsotropicTable.from_model(rgb, (24, 24, 24), interpolation="nearest")
    back = read_merl(write_merl(tmp_path / "rgb.binary", table))
    expect = table.eval(wi[subset], wo[subset])
    v = valid[subset] & ~np.isnan(expect).any(axis=1)
    assert v.sum() > 0.95 * valid[subset].sum()
    np.testing.assert_allclose(back.eval(wi[subset][v], wo[subset][v]), expect[v], rtol=RTOL)
    assert back.table.shape == (3,) + MERL_SHAPE


def test_a_table_with_other_than_three_channels_is_refused(tmp_path):
    two = IsotropicTable.from_model(CookTorrance([0.1, 0.2], 0.5, 0.3, 1.5), (4, 4, 4))
    with pytest.raises(ValueError, match="3 channels"):
        write_merl(tmp_path / "x.binary", two)
    assert not list(tmp_path.iterdir())
