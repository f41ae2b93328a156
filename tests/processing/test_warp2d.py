"""The renderers' continuous piecewise-linear 2-D warp (processing.warp2d.Marginal2D)."""

import numpy as np
import pytest

from processing.warp2d import Marginal2D

RNG_SEED = 11


def _table(rng, shape):
    """Positive densities with structure (a bump per slice), as float32 like the renderers hold them."""
    h, w = shape[-2:]
    y, x = np.meshgrid(np.linspace(0, 1, h), np.linspace(0, 1, w), indexing="ij")
    centres = rng.uniform(0.2, 0.8, shape[:-2] + (2,))
    bump = np.exp(-((x - centres[..., 0, None, None]) ** 2 + (y - centres[..., 1, None, None]) ** 2) / 0.02)
    return (0.05 + bump + 0.1 * rng.uniform(size=shape)).astype(np.float32)


@pytest.fixture(scope="module")
def warp():
    rng = np.random.default_rng(RNG_SEED)
    params = [np.array([-1.0, 0.5, 2.0], dtype=np.float32), np.array([0.0, 1.0], dtype=np.float32)]
    return Marginal2D(_table(rng, (3, 2, 9, 13)), params), params


def _points(rng, n, params):
    u = rng.uniform(size=(n, 2))
    p = [rng.uniform(v[0] - 0.3, v[-1] + 0.3, n) for v in params]  # also beyond the ends (clamped)
    return u, p


def test_sample_inverts_invert(warp):
    table, params = warp
    rng = np.random.default_rng(RNG_SEED + 1)
    u, p = _points(rng, 4000, params)
    s, pdf = table.invert(u, p)
    assert np.all((s >= 0) & (s <= 1)) and np.all(pdf > 0)
    back, pdf_back = table.sample(s, p)
    # both maps run in float64 on the same float32 tables: they are inverse to float64 rounding,
    # amplified by the quadratic solves (a few hundred ulps of 1)
    np.testing.assert_allclose(back, u, atol=1e-12)
    np.testing.assert_allclose(pdf_back, pdf, rtol=1e-10)


def test_density_is_the_jacobian_of_the_warp(warp):
    """invert's density is det(∂s/∂u): the warp is the CDF of the interpolated density."""
    table, params = warp
    rng = np.random.default_rng(RNG_SEED + 2)
    u, p = _points(rng, 500, params)
    u = np.clip(u, 0.01, 0.99)
    h = 1e-6
    ds_dx = (table.invert(u + [h, 0], p)[0] - table.invert(u - [h, 0], p)[0]) / (2 * h)
    ds_dy = (table.invert(u + [0, h], p)[0] - table.invert(u - [0, h], p)[0]) / (2 * h)
    det = ds_dx[:, 0] * ds_dy[:, 1] - ds_dx[:, 1] * ds_dy[:, 0]
    _, pdf = table.invert(u, p)
    # central differences: O(h²) truncation inside a patch; a patch edge within h adds O(h · slope)
    np.testing.assert_allclose(det, pdf, rtol=1e-4)


def test_eval_interpolates_nodes_and_normalizes_each_slice():
    rng = np.random.default_rng(RNG_SEED + 3)
    data = _table(rng, (2, 5, 7))
    params = [np.array([0.0, 1.0], dtype=np.float32)]
    raw = Marginal2D(data, params, normalize=False, sampling=False)
    yy, xx = np.meshgrid(np.linspace(0, 1, 5), np.linspace(0, 1, 7), indexing="ij")
    nodes = np.stack([xx, yy], axis=-1)
    np.testing.assert_array_equal(raw.eval(nodes, [np.zeros((5, 7))]), data[0])
    # between parameter values the tables are interpolated linearly
    mix = 0.75 * data[0].astype(float) + 0.25 * data[1].astype(float)
    np.testing.assert_allclose(raw.eval(nodes, [np.full((5, 7), 0.25)]), mix, rtol=1e-15)
    normalized = Marginal2D(data, params)
    # the bilinear interpolant's integral is the trapezoid rule on its nodes, exactly
    w = np.outer(np.r_[0.5, np.ones(3), 0.5] / 4, np.r_[0.5, np.ones(5), 0.5] / 6)
    for k in (0.0, 1.0):
        total = np.sum(w * normalized.eval(nodes, [np.full((5, 7), k)]))
        assert total == pytest.approx(1.0, rel=1e-6)  # float32 scale factor, float32 data


def test_bad_tables_are_refused():
    with pytest.raises(ValueError, match="shape"):
        Marginal2D(np.ones((3, 1)))
    with pytest.raises(ValueError, match="parameter 0 has 2 values for 3 slices"):
        Marginal2D(np.ones((3, 4, 4)), [np.array([0.0, 1.0])])
    with pytest.raises(ValueError, match="sampling=False"):
        Marginal2D(np.ones((4, 4)), sampling=False).invert(np.zeros((1, 2)))
