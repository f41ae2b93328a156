"""The ChArUco render mode: OpenCV finds the board, and calibrating on simulated views
recovers the intrinsics the views were rendered with."""

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from simulator.charuco import BoardTexture, CharucoSpec, render_charuco, view_poses  # noqa: E402
from simulator.render import Intrinsics, look_at  # noqa: E402

SPEC = CharucoSpec()  # 7 × 5 squares of 30 mm, 22 mm markers, DICT_5X5_100
K = Intrinsics(610.0, 612.0, 322.3, 238.6, 640, 480)
N_CORNERS = (SPEC.squares_x - 1) * (SPEC.squares_y - 1)


@pytest.fixture(scope="module")
def texture():
    return BoardTexture(SPEC)


def detect(image):
    corners, ids, _, _ = cv2.aruco.CharucoDetector(SPEC.board()).detectBoard(image)
    if ids is None:
        return np.zeros((0, 2)), np.zeros(0, int)
    return corners.reshape(-1, 2), ids.ravel()


@pytest.mark.parametrize("noise_dn, blur_px", [(0.0, 0.0), (2.0, 0.8)])
def test_detector_finds_every_corner_where_the_ground_truth_says(texture, noise_dn, blur_px):
    view = render_charuco(SPEC, K, look_at([0.08, -0.12, 0.4], target=[0.01, 0.0, 0.0], up=(0, 1, 0)),
                          texture=texture, noise_dn=noise_dn, blur_px=blur_px, supersample=2)
    corners, ids = detect(view.image)
    assert len(ids) == N_CORNERS
    err = np.linalg.norm(corners - view.corners_px()[ids], axis=1)
    assert err.max() < 0.5, f"corner error up to {err.max():.3f} px"


def test_ground_truth_pose_agrees_with_solvepnp(texture):
    view = render_charuco(SPEC, K, look_at([-0.1, 0.05, 0.35], up=(0, 1, 0)), texture=texture, supersample=2)
    corners, ids = detect(view.image)
    obj, img = SPEC.board().matchImagePoints(corners.reshape(-1, 1, 2).astype(np.float32), ids.reshape(-1, 1))
    ok, rvec, tvec = cv2.solvePnP(obj, img, K.matrix, K.dist_coeffs)
    assert ok
    np.testing.assert_allclose(rvec.ravel(), view.rvec, atol=3e-3)
    np.testing.assert_allclose(tvec.ravel(), view.tvec, atol=1e-3)  # m


def test_a_view_of_the_back_or_away_from_the_board_finds_nothing(texture):
    view = render_charuco(SPEC, K, look_at([0.0, 0.0, 0.4], target=[0.3, 0.0, 0.6]), texture=texture, supersample=1)
    assert len(detect(view.image)[1]) == 0
    assert view.image.max() <= 5  # background, noise only


def test_calibrating_on_ten_simulated_views_recovers_the_intrinsics(texture):
    # A lens with radial distortion; calibrateCamera is given the simulator's lens model
    # (k1, k2; no tangential terms, no k3). With all five coefficients free, ten views of
    # 24 corners leave the principal point uncertain by ~2-3 px (estimation variance: the
    # detected corners have no bias, see the test above).
    k = Intrinsics(610.0, 612.0, 322.3, 238.6, 640, 480, k1=-0.08, k2=0.02)
    objs, imgs = [], []
    for i, pose in enumerate(view_poses(10, distance_m=0.36, max_tilt_rad=0.7, seed=0)):
        view = render_charuco(SPEC, k, pose, texture=texture, supersample=2, noise_dn=1.0, seed=0, key=f"view {i}")
        corners, ids = detect(view.image)
        assert len(ids) >= N_CORNERS - 4, f"view {i}: {len(ids)} corners"
        obj, img = SPEC.board().matchImagePoints(corners.reshape(-1, 1, 2).astype(np.float32), ids.reshape(-1, 1))
        objs.append(obj)
        imgs.append(img)
    flags = cv2.CALIB_ZERO_TANGENT_DIST | cv2.CALIB_FIX_K3
    rms, matrix, dist, _, _ = cv2.calibrateCamera(objs, imgs, (k.width, k.height), None, None, flags=flags)
    assert rms < 0.3
    assert matrix[0, 0] == pytest.approx(k.fx, rel=0.005)
    assert matrix[1, 1] == pytest.approx(k.fy, rel=0.005)
    assert abs(matrix[0, 2] - k.cx) < 2.0 and abs(matrix[1, 2] - k.cy) < 2.0
    assert dist.ravel()[0] == pytest.approx(k.k1, abs=0.03)


def test_board_frame_is_opencvs():
    # the board-to-sample transform maps the board's first chessboard corner (one square in
    # from the top-left outer corner) to the upper-left quadrant of the sample (x < 0, y > 0)
    r_sb, t_sb = SPEC.board_to_sample()
    first = np.asarray(SPEC.board().getChessboardCorners(), float)[0]
    np.testing.assert_allclose(first, [SPEC.square_m, SPEC.square_m, 0.0])
    p = r_sb @ first + t_sb
    np.testing.assert_allclose(p, [-SPEC.width_m / 2 + SPEC.square_m, SPEC.height_m / 2 - SPEC.square_m, 0.0])
    assert np.linalg.det(r_sb) == pytest.approx(1.0)


def test_spec_validates():
    with pytest.raises(ValueError, match="marker_m"):
        CharucoSpec(square_m=0.02, marker_m=0.03)
    with pytest.raises(ValueError, match="2×2"):
        CharucoSpec(squares_x=1)


def test_the_simulated_board_is_the_calibrations_board():
    # one board specification and one builder, shared with calibration.board
    from calibration.board import BoardSpec as CalibrationBoardSpec
    from processing.charuco import BoardSpec, board_to_sample, charuco_board

    assert CalibrationBoardSpec is BoardSpec and isinstance(SPEC, BoardSpec)
    assert SPEC.board() is charuco_board(SPEC)
    r_sb, t_sb = board_to_sample(SPEC)
    np.testing.assert_array_equal(r_sb, SPEC.board_to_sample()[0])
    np.testing.assert_array_equal(t_sb, SPEC.board_to_sample()[1])
