"""Rendering geometry and radiometry of the simulated camera, against hand computation."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from processing.models import CookTorrance, Lambert, ModifiedPhong
from processing.pinhole import invert_distortion
from simulator.render import (
    CameraPose,
    Intrinsics,
    PointLight,
    Vignetting,
    camera_rays,
    look_at,
    render_sample,
)

S2 = np.sqrt(0.5)
K = Intrinsics(200.0, 210.0, 79.5, 59.5, 160, 120)


def test_look_at_matches_a_hand_built_rotation():
    # Camera at (0, -0.3, 0.3) aimed at the origin, up = sample normal: x_c is world +x,
    # z_c = (0, 1, -1)/√2, y_c (image down) = z_c × x_c = (0, -1, -1)/√2.
    pose = look_at([0.0, -0.3, 0.3])
    hand = np.array([[1.0, 0.0, 0.0], [0.0, -S2, -S2], [0.0, S2, -S2]])
    np.testing.assert_allclose(pose.rotation, hand, atol=1e-15)
    np.testing.assert_allclose(pose.tvec, [0.0, 0.0, 0.3 / S2], atol=1e-15)


def test_look_at_straight_down_is_well_defined():
    pose = look_at([0.0, 0.0, 0.4])
    np.testing.assert_allclose(pose.optical_axis, [0, 0, -1], atol=1e-15)
    assert np.isclose(np.linalg.det(pose.rotation), 1.0)


def test_corner_pixels_see_the_hand_computed_points_and_directions():
    c = np.array([0.0, -0.3, 0.3])
    light = np.array([0.2, 0.1, 0.5])
    res = render_sample(Lambert(0.5), K, look_at(c), PointLight(light, 3.0), sample_size_m=2.0)
    x_c, y_c, z_c = np.array([1.0, 0, 0]), np.array([0, -S2, -S2]), np.array([0, S2, -S2])
    corners = [(0, 0), (0, K.width - 1), (K.height - 1, 0), (K.height - 1, K.width - 1)]
    for row, col in corners:
        ray = (col - K.cx) / K.fx * x_c + (row - K.cy) / K.fy * y_c + z_c  # pixel centre ray, sample frame
        p = c + (-c[2] / ray[2]) * ray
        wo = (c - p) / np.linalg.norm(c - p)
        wi = (light - p) / np.linalg.norm(light - p)
        assert res.mask[row, col]
        np.testing.assert_allclose(res.point_m[row, col], p, atol=1e-13)
        np.testing.assert_allclose(res.wo[row, col], wo, atol=1e-13)
        np.testing.assert_allclose(res.wi[row, col], wi, atol=1e-13)
        e = 3.0 * wi[2] / np.sum((light - p) ** 2)
        np.testing.assert_allclose(res.irradiance_w_m2[row, col], e, rtol=1e-12)
        np.testing.assert_allclose(res.radiance_w_m2_sr[row, col], 0.5 / np.pi * e, rtol=1e-12)
    # finite distances: the corners' directions differ from the centre's by degrees
    centre_wo = res.wo[K.height // 2, K.width // 2]
    assert np.degrees(np.arccos(np.clip(res.wo[0, 0] @ centre_wo, -1, 1))) > 5


def test_lambert_centre_pixel_is_rho_over_pi_times_e():
    k = Intrinsics(300.0, 300.0, 80.0, 60.0, 160, 120)  # integer principal point: a pixel looks at the origin
    light = np.array([0.1, 0.05, 0.3])
    res = render_sample(Lambert(0.37), k, look_at([0.05, -0.1, 0.25]), PointLight(light, 2.0), 0.05)
    e = 2.0 * light[2] / np.linalg.norm(light) ** 3
    np.testing.assert_allclose(res.point_m[60, 80], [0, 0, 0], atol=1e-15)
    np.testing.assert_allclose(res.radiance_w_m2_sr[60, 80], 0.37 / np.pi * e, rtol=1e-12)


def test_point_light_from_irradiance_gives_that_irradiance_at_the_centre():
    light = PointLight.from_irradiance([0.3, 0.0, 0.4], 5.0)
    k = Intrinsics(300.0, 300.0, 80.0, 60.0, 160, 120)
    res = render_sample(Lambert(1.0), k, look_at([0.0, 0.0, 0.3]), light, 0.05)
    np.testing.assert_allclose(res.irradiance_w_m2[60, 80], 5.0, rtol=1e-12)


def test_directions_are_unit_on_the_sample_and_nan_off_it():
    res = render_sample(CookTorrance(0.2, 0.5, 0.2, 1.5), K, look_at([0.1, 0.1, 0.3]), PointLight([0, -0.2, 0.4], 1.0), 0.05)
    m = res.mask
    assert 0 < m.sum() < m.size
    for w in (res.wi, res.wo):
        np.testing.assert_allclose(np.linalg.norm(w[m], axis=-1), 1.0, atol=1e-14)
        assert np.all(w[m][:, 2] > 0)
        assert np.all(np.isnan(w[~m]))
    assert np.all(res.radiance_w_m2_sr[~m] == 0)
    assert np.all(np.abs(res.point_m[m][:, :2]) <= 0.025)


def test_rgb_model_gives_channels_and_grey_light_scales_them_alike():
    model = ModifiedPhong([0.1, 0.4, 0.7], 0.2, 20.0)
    res = render_sample(model, K, look_at([0.0, -0.1, 0.3]), PointLight([0.0, 0.1, 0.3], 1.0), 0.05)
    assert res.radiance_w_m2_sr.shape == (K.height, K.width, 3)
    coloured = render_sample(model, K, look_at([0.0, -0.1, 0.3]), PointLight([0.0, 0.1, 0.3], [1.0, 2.0, 0.5]), 0.05)
    np.testing.assert_allclose(coloured.radiance_w_m2_sr, res.radiance_w_m2_sr * [1.0, 2.0, 0.5], rtol=1e-12)


def test_camera_looking_away_sees_only_background():
    res = render_sample(Lambert(0.5), K, look_at([0.0, 0.0, 0.3], target=[0.1, 0.0, 1.0]), PointLight([0, 0, 1], 1.0), 0.05)
    assert not res.mask.any()
    assert np.all(res.radiance_w_m2_sr == 0)


@pytest.mark.parametrize("height_m", [0.0, -0.1])
def test_camera_on_or_below_the_plane_sees_only_background(height_m):
    res = render_sample(Lambert(0.5), K, look_at([0.3, 0.0, height_m], up=(0, 0, 1)), PointLight([0, 0, 1], 1.0), 0.05)
    assert not res.mask.any()


def test_grazing_camera_and_light_stay_finite():
    g = np.radians(0.3)
    cam = 0.4 * np.array([np.cos(g), 0.0, np.sin(g)])
    light = 0.4 * np.array([-np.cos(g), 0.0, np.sin(g)])
    k = Intrinsics.centred(160, 120, 2000.0)
    res = render_sample(CookTorrance(0.2, 0.8, 0.1, 1.5), k, look_at(cam), PointLight(light, 1.0), 0.05)
    assert res.mask.any()
    assert np.all(np.isfinite(res.radiance_w_m2_sr))
    assert np.all(np.isfinite(res.wo[res.mask])) and np.all(res.wo[res.mask][:, 2] > 0)
    assert res.radiance_w_m2_sr.max() > 0


def test_light_below_the_sample_lights_nothing():
    res = render_sample(Lambert(0.5), K, look_at([0.0, 0.0, 0.3]), PointLight([0.0, 0.0, -0.2], 1.0), 0.05)
    assert res.mask.any() and np.all(res.radiance_w_m2_sr == 0)


def test_dark_scene_has_zero_radiance():
    res = render_sample(Lambert(0.5), K, look_at([0.0, 0.0, 0.3]), None, 0.05)
    assert res.mask.any() and np.all(res.radiance_w_m2_sr == 0)


def test_supersampling_averages_the_texture_over_the_pixel():
    # Stripes 1 mm wide (a quarter pixel here) average to their mean at S = 4; at S = 1
    # every pixel samples a single stripe.
    k = Intrinsics(300.0, 300.0, 80.0, 60.0, 160, 120)

    def stripes(x, y):
        return (np.floor(x / 0.00025) % 2).astype(float)

    args = (Lambert(1.0), k, look_at([0.0, 0.0, 0.3]), PointLight([0, 0, 0.3], 1.0), 0.05)
    sharp = render_sample(*args, texture=stripes).radiance_w_m2_sr
    smooth = render_sample(*args, texture=stripes, supersample=4).radiance_w_m2_sr
    flat = render_sample(*args).radiance_w_m2_sr
    m = slice(50, 70), slice(70, 90)
    np.testing.assert_allclose(smooth[m] / flat[m], 0.5, atol=0.02)
    assert np.ptp(sharp[m] / flat[m]) == pytest.approx(1.0)


def test_cos4_vignetting_at_a_corner():
    f = Vignetting(cos4=True).factor(K)
    x, y = (0 - K.cx) / K.fx, (0 - K.cy) / K.fy
    assert f[0, 0] == pytest.approx(1.0 / (1 + x * x + y * y) ** 2, rel=1e-12)
    assert f.max() < 1 and f.min() == pytest.approx(f[0, 0])


def test_polynomial_vignetting_is_one_at_the_centre_and_poly_at_the_corner():
    k = Intrinsics.centred(161, 121, 200.0)
    f = Vignetting(poly=(-0.3,)).factor(k)
    assert f[60, 80] == pytest.approx(1.0)
    rho2 = (80**2 + 60**2) / (80.5**2 + 60.5**2)
    assert f[0, 0] == pytest.approx(1 - 0.3 * rho2)


def test_distorted_rays_reproject_through_opencv_to_their_pixels():
    cv2 = pytest.importorskip("cv2")
    k = Intrinsics(400.0, 410.0, 161.0, 118.0, 320, 240, k1=-0.25, k2=0.08)
    rays = camera_rays(k)
    pts, _ = cv2.projectPoints(rays.reshape(-1, 3), np.zeros(3), np.zeros(3), k.matrix, k.dist_coeffs)
    v, u = np.mgrid[0 : k.height, 0 : k.width]
    np.testing.assert_allclose(pts.reshape(k.height, k.width, 2), np.stack([u, v], axis=-1), atol=1e-6)


def test_distortion_that_folds_over_is_refused():
    with pytest.raises(ValueError, match="folds over|could not be inverted"):
        invert_distortion(np.array([0.9]), np.array([0.0]), (-1.0, 0.0, 0.0, 0.0, 0.0))


def test_pose_round_trips_through_opencv_vectors():
    pose = look_at([0.1, -0.2, 0.3], target=[0.01, 0.0, 0.0])
    again = CameraPose.from_rvec_tvec(pose.rvec, pose.tvec)
    np.testing.assert_allclose(again.rotation, pose.rotation, atol=1e-14)
    np.testing.assert_allclose(again.position_m, pose.position_m, atol=1e-14)


@pytest.mark.parametrize("bad", [np.diag([1.0, 1.0, -1.0]), 2 * np.eye(3)])
def test_pose_rejects_non_rotations(bad):
    with pytest.raises(ValueError, match="rotation"):
        CameraPose(bad, [0, 0, 1])


def test_bad_inputs_are_refused():
    with pytest.raises(ValueError, match="sample_size_m"):
        render_sample(Lambert(0.5), K, look_at([0, 0, 0.3]), None, 0.0)
    with pytest.raises(ValueError, match="supersample"):
        render_sample(Lambert(0.5), K, look_at([0, 0, 0.3]), None, 0.05, supersample=0)
    with pytest.raises(ValueError, match="width"):
        Intrinsics(100.0, 100.0, 0.0, 0.0, 0, 10)
    with pytest.raises(ValueError, match="channels"):
        render_sample(Lambert([0.1, 0.2, 0.3]), K, look_at([0, 0, 0.3]), PointLight([0, 0, 1], [1.0, 1.0]), 0.05)


@settings(max_examples=25)
@given(
    zenith=st.floats(0.0, 1.45),
    azimuth=st.floats(-np.pi, np.pi),
    distance_m=st.floats(0.05, 2.0),
    aim=st.tuples(st.floats(-0.02, 0.02), st.floats(-0.02, 0.02)),
)
def test_surface_points_project_back_to_their_pixels(zenith, azimuth, distance_m, aim):
    # Ray casting and projection agree: x_c = R (P − C), u = fx x/z + cx, v = fy y/z + cy.
    k = Intrinsics(60.0, 55.0, 20.3, 14.8, 40, 30)
    c = distance_m * np.array([np.sin(zenith) * np.cos(azimuth), np.sin(zenith) * np.sin(azimuth), np.cos(zenith)])
    pose = look_at(c, target=(*aim, 0.0))
    res = render_sample(Lambert(0.5), k, pose, PointLight([0.0, 0.3, 0.5], 1.0), 0.05)
    assert np.all(np.isfinite(res.radiance_w_m2_sr)) and np.all(res.radiance_w_m2_sr >= 0)
    rows, cols = np.nonzero(res.mask)
    xc = (res.point_m[rows, cols] - c) @ pose.rotation.T
    np.testing.assert_allclose(k.fx * xc[:, 0] / xc[:, 2] + k.cx, cols, atol=1e-6)
    np.testing.assert_allclose(k.fy * xc[:, 1] / xc[:, 2] + k.cy, rows, atol=1e-6)
    assert np.all(res.wo[res.mask][:, 2] > 0)
