"""Sample pose from a board on the holder, and per-pixel ωi/ωo against the simulator's own."""

import numpy as np
import pytest

from calibration.board import detect
from calibration.camera import CameraCalibration, calibrate, save_camera
from calibration.files import CalibrationError
from calibration.pose import estimate_pose, load_pose, pixel_geometry, save_pose
from processing.models import Lambert
from simulator.charuco import render_charuco
from simulator.render import CameraPose, PointLight, look_at, render_sample

from .scenes import BOARD, SPEC, SUPERSAMPLE, TRUE_K

cv2 = pytest.importorskip("cv2")

POSE = look_at([0.12, -0.2, 0.3], target=[0.005, 0.0, 0.0])  # 42° from the normal
LIGHT = PointLight([-0.2, 0.1, 0.45], 1.0)


def angle_deg(a, b):
    """Angle between unit vectors (exact near 0: 2 atan2(|a − b|, |a + b|))."""
    return np.degrees(2 * np.arctan2(np.linalg.norm(a - b, axis=-1), np.linalg.norm(a + b, axis=-1)))


@pytest.fixture(scope="module")
def camera(views):
    return calibrate([detect(v.image, BOARD, f"view {i}") for i, v in enumerate(views)], board=BOARD)


@pytest.fixture(scope="module")
def pose_view(texture):
    return render_charuco(SPEC, TRUE_K, POSE, light=LIGHT, texture=texture, supersample=SUPERSAMPLE, key="pose")


@pytest.fixture(scope="module")
def pose(camera, pose_view):
    return estimate_pose(detect(pose_view.image, BOARD, "pose.png"), camera, BOARD)


def test_the_pose_is_the_simulated_one(pose):
    dr = np.degrees(np.linalg.norm(cv2.Rodrigues(pose.rotation @ POSE.rotation.T)[0]))
    assert dr < 0.1
    np.testing.assert_allclose(pose.position_m, POSE.position_m, atol=1.5e-3)  # m, at 0.37 m
    assert pose.rms_px < 0.5 and pose.corners == BOARD.n_corners


def test_per_pixel_directions_within_a_tenth_of_a_degree(camera, pose):
    # the end-to-end chain: calibrated intrinsics + estimated pose -> ωi, ωo for every pixel
    # on the sample, against the directions the simulator rendered the pixels with
    g = pose.pixel_geometry(camera, LIGHT.position_m, sample_size_m=SPEC.sample_size_m)
    truth = render_sample(Lambert(1.0), TRUE_K, POSE, LIGHT, SPEC.sample_size_m)
    both = g.mask & truth.mask
    assert both.sum() > 0.99 * truth.mask.sum() > 50_000  # the same pixels see the sample (but the rim)
    assert angle_deg(g.wo[both], truth.wo[both]).max() < 0.1
    assert angle_deg(g.wi[both], truth.wi[both]).max() < 0.1
    np.testing.assert_allclose(g.point_m[both], truth.point_m[both], atol=1.5e-3)


def test_with_the_true_camera_the_directions_are_exact(pose_view):
    # pixel_geometry itself adds no error: with the simulator's camera and pose it reproduces
    # the renderer's per-pixel directions to round-off
    k = TRUE_K
    g = pixel_geometry(k.matrix, k.dist_coeffs, POSE.rotation, POSE.position_m, LIGHT.position_m, k.width, k.height,
                       sample_size_m=SPEC.sample_size_m)
    truth = render_sample(Lambert(1.0), k, POSE, LIGHT, SPEC.sample_size_m)
    assert np.array_equal(g.mask, truth.mask)
    assert angle_deg(g.wo[g.mask], truth.wo[g.mask]).max() < 1e-9
    assert angle_deg(g.wi[g.mask], truth.wi[g.mask]).max() < 1e-9
    assert np.all(np.isnan(g.wo[~g.mask])) and np.all(np.isnan(g.wi[~g.mask]))


def test_pixel_geometry_on_any_pixels_and_plain_arrays():
    k = TRUE_K
    u = np.array([[0.0, 319.5], [639.0, 322.3]])
    v = np.array([[0.0, 239.5], [479.0, 238.6]])
    g = pixel_geometry(k.matrix.tolist(), list(k.dist_coeffs), POSE.rotation.tolist(), list(POSE.position_m),
                       list(LIGHT.position_m), u_px=u, v_px=v)
    assert g.wi.shape == g.wo.shape == g.point_m.shape == (2, 2, 3) and g.mask.shape == (2, 2)
    # the principal point looks along the optical axis
    np.testing.assert_allclose(g.wo[1, 1], -POSE.optical_axis, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(g.wi[g.mask], axis=-1), 1.0)
    with pytest.raises(ValueError, match="above the sample plane"):
        pixel_geometry(k.matrix, k.dist_coeffs, POSE.rotation, [0.0, 0.0, -0.1], LIGHT.position_m, 4, 4)
    with pytest.raises(ValueError, match="proper rotation"):
        pixel_geometry(k.matrix, k.dist_coeffs, -POSE.rotation, POSE.position_m, LIGHT.position_m, 4, 4)
    skewed = k.matrix.copy()
    skewed[0, 1] = 0.5
    with pytest.raises(ValueError, match="no skew"):
        pixel_geometry(skewed, k.dist_coeffs, POSE.rotation, POSE.position_m, LIGHT.position_m, 4, 4)
    with pytest.raises(ValueError, match="4 or 5 finite coefficients"):
        pixel_geometry(k.matrix, np.zeros(8), POSE.rotation, POSE.position_m, LIGHT.position_m, 4, 4)


def test_saved_and_loaded_unchanged(pose, camera, tmp_path):
    camera = CameraCalibration(**{**camera.__dict__, "id": save_camera(camera, tmp_path).id})
    f = save_pose(pose, tmp_path)
    back = load_pose(f.path)
    assert back.id == f.id and f.id.startswith("pose-")
    np.testing.assert_array_equal(back.rotation, pose.rotation)
    np.testing.assert_array_equal(back.position_m, pose.position_m)
    assert back.board == BOARD and back.image_size == (640, 480)
    g1 = back.pixel_geometry(camera, LIGHT.position_m)
    g0 = pose.pixel_geometry(camera, LIGHT.position_m)
    np.testing.assert_array_equal(g1.wo, g0.wo)


def test_a_camera_calibration_of_another_size_or_a_wrong_board_is_refused(camera, pose_view):
    import dataclasses

    det = detect(pose_view.image, BOARD, "pose.png")
    half = dataclasses.replace(camera, width=320, height=240, id="camera-x")
    with pytest.raises(CalibrationError, match=r"pose\.png: image is 640x480 px but camera calibration camera-x is for 320x240"):
        estimate_pose(det, half, BOARD)
    wrong = dataclasses.replace(camera, fx=camera.fx * 1.5, fy=camera.fy * 0.7)  # not this camera
    with pytest.raises(CalibrationError, match=r"reprojects with [0-9.]+ px RMS .*wrong camera calibration or board"):
        estimate_pose(det, wrong, BOARD)


def test_cli_pose(gonio, camera, pose_view, tmp_path, capsys):
    cam = save_camera(camera, tmp_path / "CAM.toml").path
    image = tmp_path / "pose.png"
    cv2.imwrite(str(image), pose_view.image)
    out = tmp_path / "POSE.toml"
    assert gonio(["calibrate", "pose", str(image), "--camera", str(cam), "--out", str(out)]) == 0  # board from CAM.toml
    text = capsys.readouterr().out
    pose = load_pose(out)
    assert f"pose calibration {pose.id}: wrote {out}" in text and pose.camera_id == camera_id(cam)
    np.testing.assert_allclose(pose.position_m, POSE.position_m, atol=1.5e-3)
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((480, 640), 255, np.uint8))
    assert gonio(["calibrate", "pose", str(blank), "--camera", str(cam), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "blank.png: saturated" in err
    assert gonio(["calibrate", "pose", str(image), "--camera", str(image)]) == 2  # an image for the calibration
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pose.png: cannot be read" in err


def camera_id(path):
    from calibration.files import read_calibration

    return read_calibration(path).id


def test_the_sample_frame_is_the_simulators(pose):
    # the camera seen from the board: CameraPose in the sample frame, as the renderer takes it
    CameraPose(pose.rotation, pose.position_m)  # a proper rotation
    assert pose.position_m[2] > 0.2 and pose.position_m[1] < 0  # above the board, on the −y side


def test_the_mount_maps_the_sample_frame_into_the_nominal_one(tmp_path):
    """A sample tilted by Q and raised by t: the pose found from the nominal camera gives Q and t
    back, and moving any nominal camera and light into the sample frame reproduces the scene."""
    from dataclasses import replace

    from calibration.pose import SamplePose

    a = np.radians(3.0)
    q = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(a), -np.sin(a)], [0.0, np.sin(a), np.cos(a)]])
    t = np.array([0.001, -0.002, 0.004])
    nominal = look_at([0.0, 0.0, 0.3])
    # x_c = R_n (X_n − C_n) with X_n = Q X_s + t  =>  R = R_n Q, C = Qᵀ (C_n − t)
    pose = SamplePose(nominal.rotation @ q, q.T @ (nominal.position_m - t), np.zeros(3), np.zeros(3), 0.1, 24,
                      (640, 480), None, BOARD)
    mount = pose.mount(nominal.rotation, nominal.position_m)
    np.testing.assert_allclose(mount.rotation, q, atol=1e-12)
    np.testing.assert_allclose(mount.translation_m, t, atol=1e-12)
    assert mount.tilt_deg() == pytest.approx(3.0)
    other = look_at([0.1, 0.05, 0.25])
    r, c = mount.camera(other.rotation, other.position_m)
    x_n = np.array([0.01, 0.02, 0.0])  # a nominal-frame point, seen by both cameras alike
    np.testing.assert_allclose(r @ (mount.point(x_n) - c), other.rotation @ (x_n - other.position_m), atol=1e-12)
    # the detector configuration is saved with the pose; a file without it means θo = 0
    f = save_pose(replace(pose, detector_deg=(90.0, 15.0)), tmp_path / "p.toml")
    assert load_pose(f.path).detector_deg == (90.0, 15.0)
    body = dict(pose.to_body())
    del body["detector_phi_deg"], body["detector_theta_deg"]
    from calibration.files import write_calibration

    assert load_pose(write_calibration("pose", body, tmp_path / "old.toml").path).detector_deg == (0.0, 0.0)


def test_cli_pose_records_where_the_detector_arm_stood(gonio, camera, pose_view, tmp_path, capsys):
    cam = save_camera(camera, tmp_path / "CAM.toml").path
    image = tmp_path / "pose.png"
    cv2.imwrite(str(image), pose_view.image)
    out = tmp_path / "POSE.toml"
    assert gonio(["calibrate", "pose", str(image), "--camera", str(cam), "--out", str(out),
                  "--detector-phi", "-35.5", "--detector-theta", "20"]) == 0
    assert "taken with the detector at φo -35.5, θo 20 deg" in capsys.readouterr().out
    assert load_pose(out).detector_deg == (-35.5, 20.0)
    assert gonio(["calibrate", "pose", str(image), "--camera", str(cam), "--out", str(tmp_path / "nominal.toml")]) == 0
    capsys.readouterr()
    assert load_pose(tmp_path / "nominal.toml").detector_deg == (0.0, 0.0)  # the nominal pose

    for option, value, message in [("--detector-theta", "90", "--detector-theta: expected a number in [0, 90) deg, got 90"),
                                   ("--detector-theta", "-1", "--detector-theta: expected a number in [0, 90) deg, got -1"),
                                   ("--detector-theta", "nan", "--detector-theta: expected a number in [0, 90) deg, got nan"),
                                   ("--detector-phi", "inf", "--detector-phi: expected a finite number (deg), got inf"),
                                   ("--detector-phi", "north", "--detector-phi: expected a finite number (deg), got 'north'")]:
        refused = tmp_path / "refused.toml"
        assert gonio(["calibrate", "pose", str(image), "--camera", str(cam), "--out", str(refused), option, value]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and message in err and "Traceback" not in err, err
        assert not refused.exists()  # refused before anything is written

    assert gonio(["calibrate", "pose", "--help"]) == 0
    help_text = " ".join(capsys.readouterr().out.split())
    assert "--detector-phi DEG where the detector arm stood when IMAGE was taken: its azimuth φo" in help_text
    assert "--detector-theta DEG where the detector arm stood when IMAGE was taken: its zenith θo in [0, 90) deg" in help_text
    assert help_text.count("default 0: the nominal pose") == 2
