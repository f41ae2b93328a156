"""Camera calibration against the simulator's ground truth, and every way it must refuse."""

import numpy as np
import pytest

from calibration.board import detect
from calibration.camera import CameraCalibration, calibrate, calibrate_images, load_camera, save_camera
from calibration.files import CalibrationError
from simulator.charuco import render_charuco
from simulator.render import look_at

from .scenes import BOARD, SPEC, TRUE_K

cv2 = pytest.importorskip("cv2")


@pytest.fixture(scope="module")
def detections(views):
    return [detect(v.image, BOARD, f"view {i}") for i, v in enumerate(views)]


@pytest.fixture(scope="module")
def calibration(detections):
    return calibrate(detections, board=BOARD)


def test_twelve_views_recover_the_intrinsics(calibration):
    cal = calibration
    # the simulator's lens is k1, k2 only: the default model frees exactly those
    assert cal.model == "radial2" and cal.dist[2:].tolist() == [0.0, 0.0, 0.0]
    assert abs(cal.fx / TRUE_K.fx - 1) < 0.005 and abs(cal.fy / TRUE_K.fy - 1) < 0.005
    assert abs(cal.cx - TRUE_K.cx) < 2.0 and abs(cal.cy - TRUE_K.cy) < 2.0
    assert cal.rms_px < 0.5
    assert cal.dist[0] == pytest.approx(TRUE_K.k1, abs=0.01)
    assert len(cal.views) == 12 and not cal.rejected
    assert all(0 < v.error_px < 0.5 and 12 <= v.corners <= BOARD.n_corners for v in cal.views)
    assert cal.normal_spread_deg > 30
    # OpenCV's one-sigma uncertainties are consistent with the actual errors
    assert abs(cal.fx - TRUE_K.fx) < 4 * cal.std["fx"] and abs(cal.cx - TRUE_K.cx) < 4 * cal.std["cx"]


def test_a_torn_view_is_rejected_and_named(views, detections):
    # a frame torn by a rolling shutter (the board moved during readout): its lower half 3 px over
    img = views[3].image.copy()
    img[240:] = np.roll(img[240:], 3, axis=1)
    torn = detect(img, BOARD, "torn.png")
    cal = calibrate(detections[:8] + [torn], board=BOARD)
    assert [n for n, _ in cal.rejected] == ["torn.png"]
    assert "x the median" in cal.rejected[0][1]
    assert len(cal.views) == 8 and cal.rms_px < 0.5
    assert abs(cal.fx / TRUE_K.fx - 1) < 0.005


def test_too_few_views_is_an_error_listing_what_was_rejected(views):
    blank = np.full((480, 640), 37, np.uint8)
    with pytest.raises(CalibrationError, match=r"2 usable view\(s\), expected >= 4 \(rejected: blank\.png: blank"):
        calibrate_images([("a.png", views[0].image), ("b.png", views[1].image), ("blank.png", blank)], BOARD)


def test_square_on_views_are_refused_not_solved(texture):
    # camera straight above, moved and rolled: OpenCV alone returns fx ≈ 4200 px at 0.1 px rms
    poses = [look_at([x, y, 0.4], [x, y, 0.0], up=(np.sin(r), np.cos(r), 0.0))
             for x, y, r in [(0, 0, 0), (0.02, 0, 0.3), (-0.02, 0.01, -0.5), (0, -0.02, 1.0), (0.01, 0.02, 2.0)]]
    dets = [detect(render_charuco(SPEC, TRUE_K, p, texture=texture, supersample=1, key=f"fp{i}").image, BOARD, f"fp{i}")
            for i, p in enumerate(poses)]
    with pytest.raises(CalibrationError, match=r"all 5 views show the board square-on .*tilt the board"):
        calibrate(dets)


def test_parallel_board_planes_are_refused(texture):
    # one tilted orientation, the board only slid around in its plane: Zhang's degenerate case
    base = look_at([0.0, -0.25, 0.3], [0.0, 0.0, 0.0])
    poses = [type(base)(base.rotation, base.position_m + np.array([dx, dy, 0.0]))
             for dx, dy in [(0, 0), (0.03, 0.0), (-0.03, 0.02), (0.0, -0.03), (0.02, 0.03)]]
    dets = [detect(render_charuco(SPEC, TRUE_K, p, texture=texture, supersample=1, key=f"par{i}").image, BOARD, f"par{i}")
            for i, p in enumerate(poses)]
    with pytest.raises(CalibrationError, match=r"board planes of all 5 views are parallel within [0-9.]+°"):
        calibrate(dets)


def test_views_of_two_sizes_are_refused(detections):
    import dataclasses

    small = dataclasses.replace(detections[0], name="small.png", image_size=(320, 240))
    with pytest.raises(CalibrationError, match=r"small\.png: image size 320x240 differs from view 1's 640x480"):
        calibrate(detections[1:5] + [small])


def test_saved_and_loaded_unchanged(calibration, tmp_path):
    f = save_camera(calibration, tmp_path)
    back = load_camera(f.path)
    assert back.id == f.id and f.id.startswith("camera-")
    np.testing.assert_array_equal(back.matrix, calibration.matrix)
    np.testing.assert_array_equal(back.dist, calibration.dist)
    assert back.views == calibration.views and back.rejected == calibration.rejected and back.board == BOARD
    assert back.rms_px == calibration.rms_px and back.std == calibration.std


def test_a_malformed_camera_file_names_the_key(calibration, tmp_path):
    from calibration.files import write_calibration

    body = calibration.to_body()
    body["distortion"] = [0.1, 0.2]
    path = write_calibration("camera", body, tmp_path / "bad.toml").path
    with pytest.raises(ValueError, match=r"bad\.toml: camera\.distortion: expected 5 finite numbers"):
        load_camera(path)


def test_cli_camera_writes_the_calibration(gonio, view_files, tmp_path, capsys):
    out = tmp_path / "CAM.toml"
    args = ["calibrate", "camera", *map(str, view_files[:8]), "--board", "7x5", "--square-m", "0.03",
            "--marker-m", "0.022", "--dict", "DICT_5X5_100", "--out", str(out)]
    assert gonio(args) == 0
    text = capsys.readouterr().out
    cal = load_camera(out)
    assert f"camera calibration {cal.id}: wrote {out}" in text and "rms" in text
    assert isinstance(cal, CameraCalibration) and abs(cal.fx / TRUE_K.fx - 1) < 0.005
    assert [v.name for v in cal.views] == [str(p) for p in view_files[:8]]


def test_cli_camera_errors_are_one_line_exit_2(gonio, view_files, tmp_path, capsys):
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.zeros((480, 640), np.uint8))
    base = ["--board", "7x5", "--square-m", "0.03", "--marker-m", "0.022", "--out", str(tmp_path)]
    for images, expected in [([view_files[0], blank], "1 usable view(s), expected >= 4"),
                             ([tmp_path / "missing.png"] * 4, "no such image file")]:
        assert gonio(["calibrate", "camera", *map(str, images), *base]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and expected in err and "Traceback" not in err
    assert gonio(["calibrate", "camera", str(view_files[0]), "--board", "7", "--square-m", "0.03", "--marker-m", "0.02"]) == 2
    assert "expected SQUARES_XxSQUARES_Y" in capsys.readouterr().err
    assert not list(tmp_path.glob("*.toml"))
