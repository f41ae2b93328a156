"""The pinhole camera and OpenCV's lens model (processing.pinhole): the model against OpenCV's own
projection and against the formula worked by hand, its inverse, the camera matrix, rays."""

import importlib.util

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from processing.pinhole import (
    PinholeCamera,
    apply_distortion,
    camera_matrix,
    invert_distortion,
    normalized_to_rays,
    pixel_to_normalized,
)

K = np.array([[600.0, 0.0, 320.0], [0.0, 610.0, 240.0], [0.0, 0.0, 1.0]])


@pytest.mark.skipif(importlib.util.find_spec("cv2") is None, reason="needs OpenCV (the camera extra)")
@given(st.floats(-0.3, 0.3), st.floats(-0.1, 0.1), st.floats(-0.01, 0.01), st.floats(-0.01, 0.01), st.floats(-0.05, 0.05))
def test_the_lens_inverse_undoes_opencvs_projection(k1, k2, p1, p2, k3):
    import cv2

    k = np.array([[600.0, 0.0, 320.0], [0.0, 610.0, 240.0], [0.0, 0.0, 1.0]])
    d = np.array([k1, k2, p1, p2, k3])
    xy = np.stack(np.meshgrid(np.linspace(-0.55, 0.55, 7), np.linspace(-0.4, 0.4, 5)), axis=-1).reshape(-1, 2)
    uv, _ = cv2.projectPoints(np.c_[xy, np.ones(len(xy))], np.zeros(3), np.zeros(3), k, d)
    x, y = pixel_to_normalized(uv[:, 0, 0], uv[:, 0, 1], k, d)
    np.testing.assert_allclose(np.c_[x, y], xy, atol=1e-9)
    # the lens model itself is OpenCV's, and its inverse undoes it to round-off
    xd, yd = apply_distortion(xy[:, 0], xy[:, 1], d)
    np.testing.assert_allclose(np.c_[xd * 600.0 + 320.0, yd * 610.0 + 240.0], uv.reshape(-1, 2), atol=1e-9)
    np.testing.assert_allclose(np.stack(invert_distortion(xd, yd, d), axis=-1), xy, atol=1e-12)


def test_a_lens_that_folds_over_is_refused():
    k = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
    with pytest.raises(ValueError, match="folds over|could not be inverted"):
        pixel_to_normalized(np.array([0.0, 639.0]), np.array([0.0, 479.0]), k, [-2.0, 0.0, 0.0, 0.0, 0.0])


def test_the_camera_matrix_of_a_pinhole_camera():
    cam = PinholeCamera(600.0, 610.0, 320.0, 240.0, 640, 480)
    np.testing.assert_array_equal(cam.matrix, K)
    np.testing.assert_array_equal(camera_matrix(600.0, 610.0, 320.0, 240.0), K)


def test_the_distortion_formula_worked_by_hand():
    # (x, y) = (0.3, -0.2): r² = 0.13; radial 1 + k1 r² + k2 r⁴ + k3 r⁶; then the tangential terms
    x, y, k1, k2, p1, p2, k3 = 0.3, -0.2, -0.1, 0.02, 0.003, -0.004, 0.01
    r2 = 0.13
    radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    got = apply_distortion(x, y, [k1, k2, p1, p2, k3])
    np.testing.assert_allclose(got, (xd, yd), rtol=4 * np.finfo(float).eps)
    # four coefficients are the same lens with k3 = 0
    np.testing.assert_array_equal(apply_distortion(x, y, [k1, k2, p1, p2]), apply_distortion(x, y, [k1, k2, p1, p2, 0.0]))


def test_no_distortion_is_the_identity_and_leaves_the_input_alone():
    xd = np.array([0.1, -0.4])
    yd = np.array([0.2, 0.3])
    x, y = invert_distortion(xd, yd, np.zeros(5))
    np.testing.assert_array_equal(x, xd)
    np.testing.assert_array_equal(y, yd)
    x[0] = 7.0
    assert xd[0] == 0.1  # a copy, not the caller's array


def test_pixels_through_k_and_the_lens_inverse():
    d = [-0.2, 0.05, 0.0, 0.0, 0.0]
    x, y = pixel_to_normalized(np.array([320.0, 620.0]), np.array([240.0, 450.0]), K, d)
    assert (x[0], y[0]) == (0.0, 0.0)  # the principal point is on the axis, whatever the lens
    np.testing.assert_allclose(apply_distortion(x[1], y[1], d), (300.0 / 600.0, 210.0 / 610.0), atol=1e-12)


@pytest.mark.parametrize("k, d, match", [
    (np.eye(2), np.zeros(5), r"camera matrix must be a finite \(3, 3\) K with fx, fy > 0"),
    (np.diag([0.0, 600.0, 1.0]), np.zeros(5), "fx, fy > 0"),
    (np.array([[600.0, 0.5, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]]), np.zeros(5), "no skew"),
    (np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 2.0]]), np.zeros(5), r"\[\[fx, 0, cx\]"),
    (K, np.zeros(8), r"distortion must be 4 or 5 finite coefficients \(k1, k2, p1, p2\[, k3\]\), got \[0\.0"),
    (K, [0.1, np.nan, 0.0, 0.0], "4 or 5 finite coefficients"),
])
def test_a_camera_or_lens_it_cannot_use_is_refused(k, d, match):
    with pytest.raises(ValueError, match=match):
        pixel_to_normalized(np.array([1.0]), np.array([1.0]), k, d)


def test_rays_are_unit_vectors_through_the_normalized_points():
    x = np.array([0.0, 0.5, -3.0, 1e8])
    y = np.array([0.0, -0.25, 2.0, 0.0])
    rays = normalized_to_rays(x, y)
    np.testing.assert_allclose(np.linalg.norm(rays, axis=-1), 1.0, rtol=2 * np.finfo(float).eps)
    np.testing.assert_array_equal(rays[0], [0.0, 0.0, 1.0])
    np.testing.assert_allclose(rays[:3, :2] / rays[:3, 2:], np.c_[x, y][:3], rtol=4 * np.finfo(float).eps)
    assert rays.shape == (4, 3) and rays[3, 0] == pytest.approx(1.0) and rays[3, 2] > 0
